"""runout_corrector: the secondary quality loop as a node (section 7.6, Figure 1.6).

Measured cuttermarks in (SurfaceQuality from dps_pipeline, with each mark's knife and cusps),
corrected RunoutReference out (source VISION, a new revision), which lqg_controller switches in at
its next revolution boundary.  The pass logic is in ``correction_cycle.py``, the estimate and the
update (gain, step limit, confidence gate) in ``secondary_loop.py``; this node only converts
messages and keeps the encoder log for the pass schedule.

Inputs: RunoutReference (latched: the static one from runout_reference, an operator's, and this
node's own), ControllerStatus (which revision is in use), SpindleSample + FeedSample (table
position and spindle angle on one time base).

Diagnostics: "runout_corrector: correction" (hardware_id "cutterhead", whose run-outs it corrects) at
1 Hz, after every pass and at once on ERROR: phase, passes, quality messages per second, the pass rate
against the highest the schedule allows (rpm / (settle + sample revolutions)), every estimate, refusal
and update with its reason, the last pass as JSON.  Levels: ``planer_tools.diagnostics.corrector_level``
(ERROR diverging or no usable reference, WARN a reference, quality or estimate ignored, failed or refused).
"""
from __future__ import annotations

import json
import math
import sys
import time

from rclpy.node import Node
from std_msgs.msg import Header

from planer_msgs.msg import ControllerStatus, FeedSample, RunoutReference, SpindleSample, SurfaceProfile, SurfaceQuality
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare, knife_positions_problem
from planer_tools.machine_facts import CUTTERHEAD_RADIUS_MM, TABLE_8_7_KNIFE_COUNTS

from .correction_cycle import CorrectionCycle, CycleConfig
from .encoder_log import EncoderLog
from .marks import knife_bottom_angles_from_counts
from .secondary_loop import LoopConfig

DIAGNOSTIC_TASK = "correction"   # status name "runout_corrector: correction"
HARDWARE_ID = "cutterhead"       # the knives whose run-outs it corrects


def _finite(values) -> list:
    return [round(float(v), 5) if math.isfinite(v) else None for v in values]


class RunoutCorrectorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("runout_corrector", **kwargs)
        # Every parameter is read once, into the CorrectionCycle: read-only, so that a set at run time is
        # refused ("read-only") rather than accepted and ignored.
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        defaults = LoopConfig()
        counts = d("knife_positions_counts", list(TABLE_8_7_KNIFE_COUNTS),
                   "encoder count at which each knife is lowest")
        loop = LoopConfig(gain=d("gain", defaults.gain, "integral gain g of r <- r + g d", float_range=(0.01, 1.5)),
                          step_limit_um=d("step_limit_um", defaults.step_limit_um, "largest change per update [um]",
                                          float_range=(0.01, 50.0)),
                          converged_um=d("converged_um", defaults.converged_um,
                                         "every |estimate| below this -> converged [um]", float_range=(0.001, 10.0)),
                          min_marks_per_knife=d("min_marks_per_knife", defaults.min_marks_per_knife,
                                                "marks per visible knife needed for an estimate", int_range=(1, 100)))
        max_runout = d("max_runout_um", 20.0, "clip corrected run-outs to this [um at the cutterhead] (0 = no clip; "
                                              "0.98 x the actuators' reach of the rig is about 20 um)",
                       float_range=(0.0, 200.0))
        if problem := knife_positions_problem(counts):
            raise ValueError(problem)
        self.cycle = CorrectionCycle(CycleConfig(
            knife_count=len(counts), knife_bottom_angles_rad=tuple(knife_bottom_angles_from_counts(counts)),
            radius_mm=d("knife_radius_mm", CUTTERHEAD_RADIUS_MM,
                        "knife cutting radius [mm] (mark curvature, eq. 3.25)"),
            settle_revs=d("settle_revolutions", 50.0, "revolutions after a reference switch before marks count"),
            sample_revs=d("sample_revolutions", 6.0, "revolutions of marks per estimate"),
            max_abs_runout_um=max_runout if max_runout > 0 else None, loop=loop))
        self.encoders = EncoderLog(d("history_samples", 200000, "spindle/feed samples kept for the pass schedule",
                                     int_range=(100, 10_000_000)))
        self.loop_config = loop
        self.references_published = 0
        self.references_refused = 0
        self.qualities = 0
        self.qualities_ignored = 0
        self.estimates_failed = 0
        self.estimates_refused = 0
        self.last_reason = ""
        self._diag_base = (time.monotonic(),) + self._event_counts()
        self._feed: FeedSample | None = None
        self._rpm = math.nan
        self._base: RunoutReference | None = None   # the message the corrections copy their pulse shape from
        self.pub = self.create_publisher(RunoutReference, contract.RUNOUT_REFERENCE, contract.LATCHED)
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, HARDWARE_ID, self._judge)
        self.create_subscription(RunoutReference, contract.RUNOUT_REFERENCE, self._on_reference, contract.LATCHED)
        self.create_subscription(ControllerStatus, contract.CONTROLLER_STATUS, self._on_status, contract.RESULTS)
        self.create_subscription(SurfaceQuality, contract.SURFACE_QUALITY, self._on_quality, contract.RESULTS)
        self._sources = [first_source_subscription(self, t, topic, cb, contract.CONTROL_STREAM)[1] for t, topic, cb in
                         ((FeedSample, contract.FEED_SAMPLE, self._on_feed),
                          (SpindleSample, contract.SPINDLE_SAMPLE, self._on_spindle))]   # one driver

    # --- inputs ---
    def _on_feed(self, msg: FeedSample):
        self._feed = msg
        self.encoders.add_feed(msg.sample_index, msg.position_mm)

    def _on_spindle(self, msg: SpindleSample):
        if math.isfinite(msg.spindle_speed_rpm) and msg.spindle_speed_rpm > 0:
            self._rpm = float(msg.spindle_speed_rpm)
        self.encoders.add_spindle(msg.sample_index, msg.index_seen, msg.revolution, msg.angle_rad)

    def _rev_mm(self) -> float:
        if self._feed is None or not (self._rpm > 0) or not math.isfinite(self._feed.speed_mm_s):
            return math.nan
        return self._feed.speed_mm_s * 60.0 / self._rpm

    def _on_reference(self, msg: RunoutReference):
        try:
            self.cycle.on_reference(msg.runout_um, msg.reference_knife, msg.revision)
        except ValueError as exc:
            self.references_refused += 1
            self._report(f"reference ignored: {exc}")
            self.diagnostics.check()
            return
        self._base = msg

    def _on_status(self, msg: ControllerStatus):
        table = self._feed.position_mm if self._feed is not None else math.nan
        self.cycle.on_controller(msg.reference_revision, msg.mode == ControllerStatus.MODE_TRACKING, table,
                                 self._rev_mm())

    def _on_quality(self, msg: SurfaceQuality):
        if msg.source != SurfaceProfile.SOURCE_MEASURED or msg.heights_normalised:
            return   # heights without a scale cannot give run-outs in um
        self.qualities += 1
        n = len(msg.mark_knife)
        if not (len(msg.mark_left_mm) == len(msg.mark_right_mm) == len(msg.mark_bottom_um) == n):
            self.qualities_ignored += 1
            self._report(f"quality ignored: {n} knives for {len(msg.mark_left_mm)}/{len(msg.mark_right_mm)}/"
                         f"{len(msg.mark_bottom_um)} cusps/cusps/bottoms; expected one of each per mark")
            return
        self.cycle.add_marks(msg.mark_knife, msg.mark_left_mm, msg.mark_right_mm, msg.mark_bottom_um)
        rev_mm = self._rev_mm()
        if not self.cycle.ready(rev_mm):
            return
        log = self.encoders.table_and_angle()
        if log is None:
            self._report("estimate postponed: no encoder log yet")
            return
        try:
            result = self.cycle.step(*log, self._feed.speed_mm_s, self._rpm)
        except ValueError as exc:
            self.cycle.discard()        # not the same marks again and again
            self.estimates_failed += 1
            self._report(f"estimate failed, marks discarded: {exc}")
            return
        upd = result.update
        if not (upd.applied or upd.converged):
            self.estimates_refused += 1
        self._report(f"pass {result.pass_number} (revision {result.revision}): {upd.reason}; estimate "
                     f"{[round(v, 2) for v in result.estimate.runout_um]} um from {result.marks} marks")
        if upd.applied and not upd.converged and self._base is not None:
            out = RunoutReference(
                header=Header(stamp=self.get_clock().now().to_msg(), frame_id=frames.CUTTERHEAD),
                revision=upd.revision, source=RunoutReference.SOURCE_VISION,
                runout_um=list(upd.runout_um), knife_position_counts=list(self._base.knife_position_counts),
                reference_knife=self._base.reference_knife, pulse_shape=self._base.pulse_shape,
                pulse_width_fraction=self._base.pulse_width_fraction, rise_time_s=self._base.rise_time_s,
                fall_time_s=self._base.fall_time_s, publisher=self.get_fully_qualified_name())
            self._base = out
            self.pub.publish(out)
            self.references_published += 1
        self.diagnostics.publish(advance=False)

    def _report(self, reason: str):
        self.last_reason = reason
        self.get_logger().info(reason)

    # --- status ---
    def counters(self) -> dict:
        return {"passes": self.cycle.passes, "references_published": self.references_published,
                "references_ignored": self.references_refused, "phase": self.cycle.phase,
                "revision": self.cycle.revision}

    def _event_counts(self) -> tuple:
        return (self.qualities, self.qualities_ignored, self.references_refused, self.estimates_failed,
                self.estimates_refused, self.cycle.passes)

    def _applied_estimates_um(self) -> tuple:
        """Largest finite |estimate| [um] of each recent applied pass, oldest first."""
        return tuple(max((abs(v) for v in r.estimate.runout_um if math.isfinite(v)), default=0.0)
                     for r in self.cycle.results if r.update.applied)[-diag.DIVERGING_PASSES:]

    def _judge(self, advance: bool):
        """(level, message, values) over the window since the last 1 Hz report; ``advance`` starts the next."""
        now = time.monotonic()
        counts = self._event_counts()
        t0, *base = self._diag_base
        if advance:
            self._diag_base = (now,) + counts
        qualities, ignored, refs, failed, refused, passes = (a - b for a, b in zip(counts, base))
        w = diag.CorrectorWindow(phase=self.cycle.phase, window_s=max(now - t0, 1e-6), qualities=qualities,
                                 qualities_ignored=ignored, references_ignored=refs, estimates_failed=failed,
                                 refused=refused, passes=passes, has_reference=self.cycle.runout_um is not None,
                                 estimates_um=self._applied_estimates_um(),
                                 converged_um=self.loop_config.converged_um, last_reason=self.last_reason)
        level, message = diag.corrector_level(w)
        if level == diag.OK and self.last_reason:
            message = self.last_reason
        for problem in filter(None, (s.problem for s in self._sources)):
            level, message = diag.ERROR, f"{problem}; " + message
        revs_per_pass = self.cycle.config.settle_revs + self.cycle.config.sample_revs
        values = dict(self.counters())
        values.update({"qualities": self.qualities, "qualities_ignored": self.qualities_ignored,
                       "estimates_failed": self.estimates_failed, "estimates_refused": self.estimates_refused,
                       "window_s": w.window_s, "qualities_in_window": w.qualities, "passes_in_window": w.passes,
                       "quality_rate_hz": w.qualities / w.window_s, "pass_rate_hz": w.passes / w.window_s,
                       "expected_pass_rate_hz": self._rpm / 60.0 / revs_per_pass if self._rpm > 0 else "unknown",
                       "last_reason": self.last_reason or "none"})
        if self.cycle.results:   # the last pass, as JSON (NaN -> null) for tools that read diagnostics
            last = self.cycle.results[-1]
            values.update({k: json.dumps(v) for k, v in (
                ("last_pass_revision", last.revision), ("last_pass_reference_um", _finite(last.runout_um)),
                ("last_estimate_um", _finite(last.estimate.runout_um)), ("last_window_mm", _finite(last.window_mm)),
                ("last_marks", last.marks), ("last_applied", last.update.applied),
                ("last_converged", last.update.converged), ("last_update", last.update.reason),
                ("last_new_reference_um", _finite(last.update.runout_um)))})
        return level, message, values


def main(argv=None) -> int:
    return run_node(RunoutCorrectorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
