"""The secondary quality loop on a running machine (section 7.6, Figure 1.6): when to measure,
what to estimate from, when to republish.  Stateful bookkeeping around ``secondary_loop``;
pure Python/numpy, no ROS (the node ``runout_corrector`` feeds it messages).

One *pass* of the loop on a continuously fed workpiece:

1. a reference revision is published (static run-outs first, then each correction);
2. wait until the controller reports it in use (``ControllerStatus.reference_revision``), note
   the table position then, and let ``settle_revs`` revolutions of wood go by (the controller's
   learning converges on the new reference, ``scenarios.SETTLE_REVS``);
3. collect the camera's attributed marks cut after that point until they cover
   ``sample_revs`` revolutions (marks seen twice by overlapping profiles count once);
4. estimate each knife's dynamic run-out (``estimate_dynamic_runout``) and update the reference
   (``update_reference``: gain, step limit, confidence gate, new revision).  A refused estimate
   starts a new collection on the same reference; an applied update starts the next pass;
   a converged estimate publishes nothing and keeps watching (a later drift starts passes again).

Marks are placed on the workpiece by the feed encoder: a mark at workpiece x was cut when the
table stood at x, so "cut after the settling point" is "left cusp beyond that table position".
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from planer_tools.cuttermark_table import CutterMarks

from .marks import curvature_radius_mm
from .secondary_loop import (LoopConfig, ReferenceUpdate, RunoutEstimate, estimate_dynamic_runout,
                             pass_schedule, update_reference)

__all__ = ["CycleConfig", "CorrectionCycle", "PassResult", "PHASES", "same_mark"]

PHASES = ("no_reference", "waiting_for_controller", "settling", "collecting", "converged")


def same_mark(left_mm: float, right_mm: float, other_left_mm: float, other_right_mm: float) -> bool:
    """Two measurements of one cuttermark (overlapping profiles see it twice): centres within a
    quarter of the first one's width."""
    return abs(0.5 * (left_mm + right_mm) - 0.5 * (other_left_mm + other_right_mm)) < 0.25 * (right_mm - left_mm)


@dataclass(frozen=True)
class CycleConfig:
    knife_count: int
    knife_bottom_angles_rad: tuple
    radius_mm: float
    settle_revs: float = 50.0
    sample_revs: float = 6.0
    max_abs_runout_um: float | None = None   # e.g. 0.98 x the actuators' reach at the cutterhead
    loop: LoopConfig = LoopConfig()

    def __post_init__(self):
        def bad(name, expected):
            raise ValueError(f"CycleConfig.{name} = {getattr(self, name)!r}: expected {expected}")
        if not (isinstance(self.knife_count, int) and self.knife_count >= 2):
            bad("knife_count", "an integer >= 2 (one knife has nothing to compare)")
        if len(self.knife_bottom_angles_rad) != self.knife_count:
            bad("knife_bottom_angles_rad", f"one angle per knife ({self.knife_count})")
        if not (math.isfinite(self.radius_mm) and self.radius_mm > 0):
            bad("radius_mm", "a finite radius > 0 mm")
        if not (math.isfinite(self.settle_revs) and self.settle_revs >= 0):
            bad("settle_revs", ">= 0 revolutions")
        if not (math.isfinite(self.sample_revs) and self.sample_revs >= 1):
            bad("sample_revs", ">= 1 revolution")
        if self.max_abs_runout_um is not None and not (math.isfinite(self.max_abs_runout_um)
                                                       and self.max_abs_runout_um > 0):
            bad("max_abs_runout_um", "None or a finite value > 0 um")


@dataclass(frozen=True)
class PassResult:
    """One estimate of the loop: what was measured, what it did to the reference."""

    pass_number: int
    revision: int                 # the reference the marks were cut with
    runout_um: tuple              # that reference
    window_mm: tuple              # workpiece stretch the marks came from
    marks: int
    estimate: RunoutEstimate
    update: ReferenceUpdate


class CorrectionCycle:
    def __init__(self, config: CycleConfig):
        self.config = config
        self.phase = "no_reference"
        self.runout_um: tuple | None = None
        self.reference_knife = 0
        self.revision = 0            # revision of the reference the loop works on
        self.latest_revision = 0     # highest revision seen on the topic (any publisher)
        self.passes = 0
        self.results: deque[PassResult] = deque(maxlen=100)   # the latest passes (a node runs for months)
        self._count_from_mm = math.nan   # marks count from this workpiece x (settled wood)
        self._marks: list[tuple] = []   # (knife, left, right, bottom)

    # --- inputs ---------------------------------------------------------------------------
    def on_reference(self, runout_um, reference_knife: int, revision: int) -> None:
        """A reference on the topic (from the static source, the operator, or this loop)."""
        r = tuple(float(v) for v in runout_um)
        if len(r) != self.config.knife_count:
            raise ValueError(f"reference revision {revision} has {len(r)} run-outs; the loop is configured "
                             f"for {self.config.knife_count} knives")
        if not all(math.isfinite(v) for v in r):
            raise ValueError(f"reference revision {revision}: non-finite run-out")
        self.latest_revision = max(self.latest_revision, int(revision))
        if self.runout_um is not None and int(revision) == self.revision and r == self.runout_um:
            return                                     # our own publication coming back
        self.runout_um, self.reference_knife, self.revision = r, int(reference_knife), int(revision)
        self._restart("waiting_for_controller")

    def on_controller(self, reference_revision: int, tracking: bool, table_mm: float, rev_mm: float) -> None:
        """Controller status: the revision in use and whether it tracks; table position [mm] now and the
        feed per revolution [mm] (for the settling distance)."""
        if self.phase == "waiting_for_controller" and tracking and int(reference_revision) == self.revision \
                and math.isfinite(table_mm) and math.isfinite(rev_mm) and rev_mm > 0:
            self._count_from_mm = table_mm + self.config.settle_revs * rev_mm
            self.phase = "settling"
        elif self.phase in ("settling", "collecting", "converged") and (
                not tracking or int(reference_revision) != self.revision):
            self._restart("waiting_for_controller")      # fault or another reference: measure again

    def add_marks(self, knife, left_mm, right_mm, bottom_um) -> int:
        """Measured, attributed marks (workpiece x); returns how many were new and usable."""
        if self.phase not in ("settling", "collecting", "converged"):
            return 0
        added = 0
        for k, a, b, h in zip(knife, left_mm, right_mm, bottom_um):
            if not (0 <= int(k) < self.config.knife_count and math.isfinite(a) and math.isfinite(b) and b > a) \
                    or a < self._count_from_mm:
                continue
            if any(same_mark(a, b, m[1], m[2]) for m in self._marks):
                continue                                  # the same mark in an overlapping profile
            self._marks.append((int(k), float(a), float(b), float(h)))
            added += 1
        if added and self.phase == "settling":
            self.phase = "collecting"
        return added

    def ready(self, rev_mm: float) -> bool:
        """Enough marks for an estimate: they span ``sample_revs`` revolutions."""
        if self.phase not in ("collecting", "converged") or not self._marks:
            return False
        lo, hi = self._span()
        return hi - lo >= self.config.sample_revs * rev_mm

    # --- the estimate ---------------------------------------------------------------------
    def step(self, table_mm, spindle_angle_rad, feed_mm_s: float, rpm: float) -> PassResult:
        """Estimate from the collected marks and update the reference (see the module docstring)."""
        cfg = self.config
        marks = sorted(self._marks, key=lambda m: m[1])
        left, right = np.array([m[1] for m in marks]), np.array([m[2] for m in marks])
        unknown = np.full(len(marks), np.nan)   # lowest point and cusp heights: not in SurfaceQuality's subset
        am = CutterMarks.build(unknown, right - left, unknown, left, right, unknown, unknown,
                               np.array([m[3] for m in marks]), knife=np.array([m[0] for m in marks], int))
        lo, hi = self._span()
        # the encoder log of this stretch only: pass_schedule fits one line (constant feed and speed)
        rev_mm = feed_mm_s * 60.0 / rpm
        tab = np.asarray(table_mm, np.float64)
        near = (tab >= lo - 2.0 * rev_mm) & (tab <= hi + 2.0 * rev_mm)
        passes = pass_schedule(tab[near], np.asarray(spindle_angle_rad, np.float64)[near],
                               cfg.knife_bottom_angles_rad).select(lo, hi)
        rc = curvature_radius_mm(cfg.radius_mm, feed_mm_s, rpm)
        est = estimate_dynamic_runout(am, passes, cfg.knife_count, self.reference_knife, rc, cfg.loop)
        upd = update_reference(self.runout_um, self.reference_knife, max(self.revision, self.latest_revision), est,
                               cfg.loop, cfg.max_abs_runout_um)
        self.passes += 1
        result = PassResult(self.passes, self.revision, self.runout_um, (lo, hi), len(marks), est, upd)
        self.results.append(result)
        if upd.applied and not upd.converged:
            self.runout_um, self.revision = tuple(upd.runout_um), int(upd.revision)
            self.latest_revision = self.revision
            self._restart("waiting_for_controller")
        else:   # converged (nothing published) or refused by the gate: measure on, same reference
            self._restart("converged" if upd.converged else "collecting", count_from_mm=hi)
        return result

    def discard(self) -> None:
        """Drop the collected marks (an estimate that could not be made): collect afresh after them."""
        if self._marks:
            self._restart("collecting", count_from_mm=self._span()[1])

    # --- internals ------------------------------------------------------------------------
    def _span(self):
        return min(m[1] for m in self._marks), max(m[2] for m in self._marks)

    def _restart(self, phase: str, count_from_mm: float = math.nan) -> None:
        self._marks = []
        self.phase = phase
        self._count_from_mm = count_from_mm
