"""Cut the workpiece from the simulated cutterhead trajectory, a block of revolutions at a time.

The simulated machine records, every control period, the ground-truth cutterhead centre
(vertical and horizontal, um, at the cutterhead) and the true spindle angle.  Once a block of
``revs_per_profile`` revolutions plus one lead-out revolution has been recorded (and one lead-in
before it), the surface simulator (``ecat.simulate_trajectory``) cuts that block with the knives'
radii and angular positions, so compensation and vibration show up in the wood exactly as the
knives would leave it.  Pure Python, no ROS: the node only converts the result to a message.

The surface simulator feeds at one constant speed (x = v_f t), so only wood cut at the set feed
speed is cut here: while the table is still accelerating (its first <= 50 ms, section 6.4), or
whenever its speed differs from the set speed, the pending block is dropped and the next one starts
a lead-in revolution after the table is back at speed (``samples_off_speed`` counts them).

Knife positions are encoder counts at which each knife is lowest (Tables 8.6-8.7); the plant's
encoder counts from the index, which is at true angle 0, so knife k is lowest when the true
angle equals 2*pi*count_k/2000.  The ECAT clock convention is that knife 1 points along -x a
quarter of a turn before its lowest point (``knife_paths`` module docstring).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV, TWO_PI

from . import ecat



@dataclass(frozen=True)
class CutProfile:
    """One ground-truth profile: uniform heights and where they lie on the workpiece."""

    start_position_mm: float   # workpiece x (feed-table position) of heights_um[0]
    spacing_mm: float
    heights_um: np.ndarray     # above the deepest point of this profile
    surface: ecat.Surface      # marks and knives, for consumers that want them
    first_revolution: int      # 0-based revolution (of the recording) of the first cut revolution


@dataclass(frozen=True)
class CutBlock:
    """A recorded block of revolutions, ready to cut (a snapshot: safe to cut on another thread)."""

    recorder: "SurfaceRecorder"
    t0_s: float
    times_s: np.ndarray
    vertical_um: np.ndarray
    horizontal_um: np.ndarray
    feed_position_mm: np.ndarray
    first_revolution: int

    def cut(self) -> CutProfile:
        r = self.recorder
        surface = ecat.simulate_trajectory(
            r.params, self.times_s, self.vertical_um, self.horizontal_um, model=r.model,
            revs=r.revs_per_profile, t0_s=self.t0_s, knife_angles_rad=r.knife_angles_rad)
        x_mm, heights_um = ecat.resample_uniform(surface, r.spacing_mm)
        # ECAT's x is v_f * t on the plant clock; the workpiece x is the feed-table position.
        offset_mm = float(np.interp(self.t0_s, self.times_s, self.feed_position_mm)) - r.params.feed_mm_s * self.t0_s
        return CutProfile(float(x_mm[0]) + offset_mm, r.spacing_mm, heights_um, surface, self.first_revolution)


class SurfaceRecorder:
    """Accumulates (t, angle, vertical, horizontal, feed position) and yields cut profiles."""

    def __init__(self, radii_mm, knife_positions_counts, rpm: float, feed_mm_s: float, *,
                 counts_per_rev: int = ENCODER_COUNTS_PER_REV, revs_per_profile: int = 3, spacing_mm: float = 0.01,
                 model: str = "ecat"):
        if revs_per_profile < 1:
            raise ValueError(f"revs_per_profile = {revs_per_profile}: expected >= 1")
        if len(radii_mm) != len(knife_positions_counts):
            raise ValueError(f"knife_positions_counts has {len(knife_positions_counts)} entries: "
                             f"expected one per knife ({len(radii_mm)})")
        self.params = ecat.CuttingParams(tuple(float(r) for r in radii_mm), float(feed_mm_s), float(rpm))
        ecat.validate_params(self.params)
        first = knife_positions_counts[0]
        self.knife_angles_rad = tuple(TWO_PI * ((c - first) % counts_per_rev) / counts_per_rev
                                      for c in knife_positions_counts)
        self.knife1_angle_rad = TWO_PI * first / counts_per_rev
        self.period_s = 60.0 / float(rpm)
        self.revs_per_profile = int(revs_per_profile)
        self.spacing_mm = float(spacing_mm)
        self.model = model
        self._t, self._vert, self._horiz, self._feed = [], [], [], []
        self._next_t0_s = None   # ECAT t0 of the next block (knife 1 points along -x)
        self._blocks = 0
        self.samples_off_speed = 0

    def add(self, time_s: float, true_angle_rad: float, vertical_um: float, horizontal_um: float,
            feed_position_mm: float, feed_speed_mm_s: float | None = None):
        """Record one sample; return a CutProfile when a block is complete, else None.
        ``feed_speed_mm_s``: the table's speed now (None: assumed at the set speed)."""
        block = self.add_deferred(time_s, true_angle_rad, vertical_um, horizontal_um, feed_position_mm,
                                  feed_speed_mm_s)
        return None if block is None else block.cut()

    def add_deferred(self, time_s: float, true_angle_rad: float, vertical_um: float, horizontal_um: float,
                     feed_position_mm: float, feed_speed_mm_s: float | None = None):
        """As `add`, but a complete block comes back uncut (`CutBlock.cut()` does the work, milliseconds),
        so a real-time loop can hand it to a worker instead of missing its deadline."""
        if feed_speed_mm_s is not None and abs(feed_speed_mm_s - self.params.feed_mm_s) > 1e-9 * self.params.feed_mm_s:
            self.samples_off_speed += 1    # ramp or speed change: ECAT's x = v_f t does not hold
            self._t, self._vert, self._horiz, self._feed = [], [], [], []
            self._next_t0_s = None
            return None
        self._t.append(time_s)
        self._vert.append(vertical_um)
        self._horiz.append(horizontal_um)
        self._feed.append(feed_position_mm)
        if self._next_t0_s is None:
            # First time knife 1 is a quarter turn before its lowest point, one lead-in turn later.
            phase = (self.knife1_angle_rad - math.pi / 2 - true_angle_rad) % TWO_PI
            self._next_t0_s = time_s + phase / TWO_PI * self.period_s + self.period_s
        t0 = self._next_t0_s
        if time_s < t0 + (self.revs_per_profile + 2) * self.period_s:  # lead-out turn fully recorded
            return None
        block = CutBlock(self, t0, np.asarray(self._t), np.asarray(self._vert), np.asarray(self._horiz),
                         np.asarray(self._feed), self._blocks * self.revs_per_profile)
        self._blocks += 1
        self._next_t0_s = t0 + self.revs_per_profile * self.period_s
        self._drop_before(self._next_t0_s - 1.5 * self.period_s)
        return block

    def _drop_before(self, t_s: float):
        keep = next((i for i, t in enumerate(self._t) if t >= t_s), len(self._t))
        keep = max(0, keep - 1)
        del self._t[:keep], self._vert[:keep], self._horiz[:keep], self._feed[:keep]
