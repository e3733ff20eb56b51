"""Frame validation for the pipeline node: use a frame, or skip it and say why.

A photometric pair needs two frames of the same size and type, lit by different lights, the
second triggered further along the workpiece (the encoder moving forward, eq. 4.14) but not so
far that the frames no longer overlap (eq. 4.15), and not so saturated that no profile can be
trusted: clipped highlights are masked out of the reconstruction (``photometric``), so a frame is
refused only when its dilated full-scale pixels leave more than ``max_untrusted_column_fraction``
of its columns with fewer than a quarter of their rows, or cover more than
``max_highlight_fraction`` of it (``saturation.saturation_report``; the pair's own check adds the
unclipped highlights).  The node skips, counts and reports invalid frames by ``FrameCheck.reason``.
No ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .saturation import MAX_MASKED_FRACTION, MAX_UNTRUSTED_COLUMN_FRACTION, saturation_report

__all__ = ["FrameInfo", "FrameCheck", "validate_frame", "REASONS"]

REASONS = ("ok", "wrong_size", "wrong_type", "bad_light", "missing_partner", "same_light",
           "encoder_backwards", "encoder_stalled", "shift_too_large", "saturated")


@dataclass(frozen=True)
class FrameInfo:
    """What validation needs to know about a frame (the image itself, or its partner's)."""

    shape: tuple[int, int]
    dtype: str
    light_index: int
    encoder_count: int

    @classmethod
    def of(cls, image, light_index: int, encoder_count: int) -> "FrameInfo":
        img = np.asarray(image)
        return cls(tuple(img.shape), str(img.dtype), int(light_index), int(encoder_count))


@dataclass(frozen=True)
class FrameCheck:
    valid: bool
    reason: str  # one of REASONS
    detail: str  # one line: what, where, expected
    saturated_fraction: float = 0.0  # pixels at full scale (0 when not checked that far)

    def __bool__(self) -> bool:
        return self.valid


def _fail(reason: str, detail: str) -> FrameCheck:
    return FrameCheck(False, reason, detail)


def validate_frame(image, light_index: int, encoder_count: int, partner: FrameInfo | None = None,
                   *, expected_shape=(964, 1292), allowed_dtypes=("uint8", "uint16"),
                   bits: int | None = None, n_lights: int = 3, px_per_count: float = 0.2425,
                   min_overlap_px: int = 16,
                   max_untrusted_column_fraction: float = MAX_UNTRUSTED_COLUMN_FRACTION,
                   max_highlight_fraction: float = MAX_MASKED_FRACTION,
                   require_partner: bool = True, moving: bool = False) -> FrameCheck:
    """Check a frame against the camera's format and against its partner (the frame before it).

    ``bits``: significant bits (12 for Mono16 frames holding 12-bit data); default the dtype's.
    ``max_untrusted_column_fraction``, ``max_highlight_fraction``: the saturation limits (module
    docstring).
    ``partner`` None with ``require_partner``: the frame cannot be paired (``missing_partner``).
    ``moving``: the feed is running, so an unchanged count is a fault (a static pair is fine).
    """
    img = np.asarray(image)
    if img.ndim != 2:
        return _fail("wrong_size", f"frame {encoder_count}: got shape {img.shape}; "
                                   f"expected a 2-D mono image {tuple(expected_shape)}")
    if expected_shape is not None and tuple(img.shape) != tuple(expected_shape):
        return _fail("wrong_size", f"frame {encoder_count}: got {img.shape[1]} x {img.shape[0]} px; "
                                   f"expected {expected_shape[1]} x {expected_shape[0]} px")
    if str(img.dtype) not in allowed_dtypes:
        return _fail("wrong_type", f"frame {encoder_count}: got dtype {img.dtype}; "
                                   f"expected one of {', '.join(allowed_dtypes)}")
    if not (isinstance(light_index, (int, np.integer)) and 0 <= light_index < n_lights):
        return _fail("bad_light", f"frame {encoder_count}: light index {light_index!r}; "
                                  f"expected 0..{n_lights - 1}")
    if partner is None:
        if require_partner:
            return _fail("missing_partner", f"frame {encoder_count}: no partner frame to pair with; "
                                            "expected a previous frame under another light")
    else:
        if tuple(partner.shape) != tuple(img.shape) or partner.dtype != str(img.dtype):
            return _fail("wrong_size" if tuple(partner.shape) != tuple(img.shape) else "wrong_type",
                         f"frame {encoder_count}: {img.shape} {img.dtype} but its partner "
                         f"{partner.encoder_count} is {tuple(partner.shape)} {partner.dtype}; "
                         "expected the same size and type")
        if partner.light_index == light_index:
            return _fail("same_light", f"frame {encoder_count}: light {light_index} as its partner "
                                       f"{partner.encoder_count}; expected alternating lights")
        step = int(encoder_count) - int(partner.encoder_count)
        if step < 0:
            return _fail("encoder_backwards", f"frame {encoder_count}: encoder moved backwards by "
                                              f"{-step} counts since {partner.encoder_count}; "
                                              "expected forward feed")
        if step == 0 and moving:
            return _fail("encoder_stalled", f"frame {encoder_count}: same encoder count as its "
                                            "partner while the feed is moving; expected the "
                                            "workpiece to have advanced (encoder or trigger fault)")
        shift = step * px_per_count
        if shift > img.shape[1] - min_overlap_px:
            return _fail("shift_too_large", f"frame {encoder_count}: shift {shift:.1f} px "
                                            f"({step} counts x {px_per_count:g} px) since partner "
                                            f"{partner.encoder_count}; expected at most "
                                            f"{img.shape[1] - min_overlap_px} px (>= {min_overlap_px} "
                                            "common columns)")
    full = (1 << (bits or img.dtype.itemsize * 8)) - 1
    sat = saturation_report(img, full, max_untrusted_column_fraction=max_untrusted_column_fraction,
                            max_masked_fraction=max_highlight_fraction)
    if not sat.usable:
        return FrameCheck(False, "saturated", sat.problem(f"frame {encoder_count}"), sat.saturated_fraction)
    return FrameCheck(True, "ok", "", sat.saturated_fraction)
