"""What the camera's pair pipeline (``pair_pipeline``) takes and gives: frames, its configuration (the
``dps_pipeline`` parameters), the machining it measures, pairs and stitched profiles.  No ROS.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from planer_tools.cuttermark_table import CutterMarks
from planer_tools.machine_facts import TABLE_8_7_KNIFE_COUNTS

from . import near_light
from . import photometric as ph
from .lighting import AZIMUTHS_DEG, ZENITH_DEG
from .saturation import MAX_MASKED_FRACTION, MAX_UNTRUSTED_COLUMN_FRACTION
from .validation import FrameInfo

__all__ = ["Frame", "PipelineConfig", "Machining", "StitchedProfile", "PairMeasurement", "SATURATED_WARN_FRACTION"]

# Diagnostics WARN above 5 % of a frame's pixels saturated: the highlights tested to reconstruct with
# correlation >= 0.97 and the marks right (vision_ps/test/test_highlights.py) reach 5 %; beyond, the
# refusal (saturation.MAX_MASKED_FRACTION, ~10 % clipped) comes near.
SATURATED_WARN_FRACTION = 0.05


@dataclass
class Frame:
    """One camera frame: image, frame_index, light, the feed-encoder count latched at the trigger."""

    image: np.ndarray
    index: int
    light: int
    count: int
    px_per_mm: float
    exposure_s: float
    stamp: object = None          # passed through to the profile (the node's header stamp)
    info: FrameInfo | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.info is None:
            self.info = FrameInfo.of(self.image, self.light, self.count)


@dataclass(frozen=True)
class PipelineConfig:
    """The ``dps_pipeline`` parameters (0 = unknown/automatic where noted there)."""

    px_per_count: float = 0.0
    mm_per_count: float = 0.0
    zenith_deg: float = ZENITH_DEG
    azimuths_deg: tuple = tuple(AZIMUTHS_DEG)
    k1: float = -0.11749
    knife_radius_mm: float = 0.0
    radius_from_ground_truth: bool = False
    rpm: float = 0.0
    feed_mm_s: float = 0.0
    knife_positions_counts: tuple = TABLE_8_7_KNIFE_COUNTS
    cutterhead_offset_mm: float = 100.0
    profile_every_pairs: int = 4
    stitch_taper_mm: float = 2.0
    width_px: int = 1292
    height_px: int = 964
    bits: int = 12
    max_untrusted_column_fraction: float = MAX_UNTRUSTED_COLUMN_FRACTION
    max_highlight_fraction: float = MAX_MASKED_FRACTION
    saturated_warn_fraction: float = SATURATED_WARN_FRACTION
    trigger_latency_s: float = 10e-6
    history_samples: int = 200000
    light_positions_mm: str = near_light.COLLIMATED
    flat1: str = ""                # flat files (flat_field) of lights 0 and 1; "" = none
    flat2: str = ""


@dataclass(frozen=True)
class Machining:
    """What the machine cuts with (a ground-truth profile's MachiningParameters)."""

    knife_count: int = 0
    knife_radii_mm: tuple = ()
    spindle_speed_rpm: float = 0.0
    feed_speed_mm_s: float = 0.0


@dataclass
class StitchedProfile:
    """A stitched profile on the workpiece and its measured, attributed marks."""

    x_mm: np.ndarray
    spacing_mm: float
    measurement: ph.ProfileMeasurement  # its marks with knife and revolution attributed
    own: np.ndarray                 # per mark: a trough of its own (surface_stats.has_own_trough)
    visible_knives: list            # 0-based
    knife_count: int
    radii_mm: list | None
    rpm: float | None
    feed_mm_s: float | None
    pitch_mm: float | None
    stamp: object = None
    saturated_fraction: float = 0.0  # the largest of its frames' pixels at full scale
    filled_fraction: float = 0.0     # the largest of its pairs' profile samples filled along x


@dataclass
class PairMeasurement:
    """One pair reconstructed with its marks, placed on the workpiece."""

    result: ph.PairResult
    table_mm: float                 # encoder's table position at image 1's mid-exposure
    x_mm: np.ndarray                # workpiece x of result.x_mm
    marks: CutterMarks              # workpiece frame, knives attributed (secondary_loop.marks_from_measurement)

    @property
    def saturated_fraction(self) -> float:
        """The larger of the two frames' fractions of pixels at full scale."""
        return max(self.result.saturated_fraction)
