"""defect_classifier: SurfaceProfile in, DefectDiagnosis out (thesis chapter 5), a thin ROS shell.

Diagnoses every profile of the configured source (measured by default; ground truth for
simulation studies) with `diagnosis.diagnose`. A profile that cannot be diagnosed (too short,
NaN, inconsistent parameters) is skipped, counted, and its reason logged; nothing is published from it.
Without its knowledge base (``model_path``, "" = the packaged network bank) it runs and skips every profile.

Diagnostics: "defect_classifier: classification" (hardware_id "active-spindle", whose vibration it
diagnoses) at 1 Hz and at once on ERROR: profiles classified against profiles received per second,
skips and the last reason, the busy fraction over the last profiles.  Levels:
``planer_tools.diagnostics.classifier_level`` (ERROR without a knowledge base, WARN skipped or falling behind).
"""
import math
import sys
import time
from collections import deque

import numpy as np
from rclpy.node import Node

from planer_msgs.msg import DefectDiagnosis, SurfaceProfile
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from .diagnosis import DiagnosisInputError, diagnose, load_model

DIAGNOSTIC_TASK = "classification"   # status name "defect_classifier: classification"
HARDWARE_ID = "active-spindle"       # the spindle whose vibration it diagnoses
RECENT_PROFILES = 5                  # the busy fraction is judged over this many profiles
SOURCES = {"measured": SurfaceProfile.SOURCE_MEASURED, "ground_truth": SurfaceProfile.SOURCE_GROUND_TRUTH}


class DefectClassifierNode(Node):
    def __init__(self, **kwargs):
        super().__init__("defect_classifier", **kwargs)
        # Both parameters are read once, here: read-only, so that a set at run time is refused ("read-only")
        # rather than accepted and ignored.
        source = declare(self, "source", "measured", "which profiles to diagnose: 'measured' or 'ground_truth'",
                         read_only=True)
        if source not in SOURCES:
            raise ValueError(f"parameter source = {source!r}: expected one of {sorted(SOURCES)}")
        self.source = SOURCES[source]
        self.cutoff_mm = declare(self, "cutoff_mm", 0.1, "Gaussian roughness filter cut-off [mm], 0 = off, at most 10",
                                 float_range=(0.0, 10.0), read_only=True)
        if not (math.isfinite(self.cutoff_mm) and self.cutoff_mm >= 0):
            raise ValueError(f"parameter cutoff_mm = {self.cutoff_mm}: expected >= 0 mm")
        topic = contract.GROUND_TRUTH_PROFILE if self.source == SurfaceProfile.SOURCE_GROUND_TRUTH \
            else contract.MEASURED_PROFILE
        model_path = declare(self, "model_path", "", "knowledge base: the trained network bank (JSON); "
                             "'' = the packaged one", read_only=True)
        self.model, self.model_problem = None, ""
        try:
            self.model = load_model(model_path or None)
        except (OSError, ValueError, KeyError) as exc:
            self.model_problem = str(exc)
            self.get_logger().error(f"no knowledge base, every profile is skipped: {exc}")
        self.received = 0
        self.diagnosed = 0
        self.skipped = 0
        self._recent = deque(maxlen=RECENT_PROFILES + 1)   # (start_s, busy_s) of the latest profiles
        self.last_skip_reason = ""
        self._diag_base = (time.monotonic(), 0, 0, 0)   # t, received, diagnosed, skipped
        self.pub = self.create_publisher(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, contract.RESULTS)
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, HARDWARE_ID, self._judge)
        self.create_subscription(SurfaceProfile, topic, self._on_profile, contract.RESULTS)

    def _on_profile(self, msg: SurfaceProfile):
        if msg.source != self.source:
            return
        self.received += 1
        t0 = time.monotonic()
        try:
            self._classify(msg)
        finally:
            self._recent.append((t0, time.monotonic() - t0))
        self.diagnostics.check()

    def _classify(self, msg: SurfaceProfile):
        p = msg.params
        radii = list(p.knife_radii_mm)
        x_mm = msg.start_position_mm + msg.sample_spacing_mm * np.arange(len(msg.heights))
        try:
            if self.model is None:
                raise DiagnosisInputError("model_path", self.model_problem, "a knowledge base")
            if msg.normalised:
                raise DiagnosisInputError("heights", "normalised heights", "heights in um")
            if radii and len(radii) != int(p.knife_count):
                raise DiagnosisInputError("params.knife_radii_mm", f"{len(radii)} radii for {p.knife_count} knives",
                                          "one radius per knife (or none)")
            if not (math.isfinite(msg.sample_spacing_mm) and msg.sample_spacing_mm > 0):
                raise DiagnosisInputError("sample_spacing_mm", f"got {msg.sample_spacing_mm}", "a spacing > 0 mm")
            d = diagnose(x_mm, np.asarray(msg.heights), int(p.knife_count), p.spindle_speed_rpm, p.feed_speed_mm_s,
                         radius_mm=float(np.mean(radii)) if radii else None,
                         cutoff_mm=self.cutoff_mm or None, model=self.model)
        except ValueError as exc:  # DiagnosisInputError and other refusals: skip, count, say why
            self.skipped += 1
            self.last_skip_reason = str(exc)
            self.get_logger().warning(f"profile skipped: {exc}")
            return
        out = DefectDiagnosis(header=msg.header, vibration_class=d.vibration_class,
                              oscillations_per_rev=float(d.per_rev), amplitude_um=float(d.amplitude_um),
                              confidence=float(d.confidence), notes=list(d.notes))
        if len(d.pca) == 3:
            out.pca_coefficients = [float(v) for row in d.pca for v in row]
        else:
            out.pca_coefficients = [math.nan] * 9
        out.runout_um = [math.nan if r is None else float(r) for r in d.runouts_um]
        self.pub.publish(out)
        self.diagnosed += 1

    def _judge(self, advance: bool):
        """(level, message, values) over the window since the last 1 Hz report; ``advance`` starts the next."""
        now = time.monotonic()
        t0, received0, diagnosed0, skipped0 = self._diag_base
        if advance:
            self._diag_base = (now, self.received, self.diagnosed, self.skipped)
        recent = list(self._recent)
        w = diag.ClassifierWindow(window_s=max(now - t0, 1e-6), received=self.received - received0,
                                  classified=self.diagnosed - diagnosed0, skipped=self.skipped - skipped0,
                                  duty=diag.duty([t for t, _ in recent], [b for _, b in recent]),
                                  model_problem=self.model_problem, last_skip=self.last_skip_reason)
        level, message = diag.classifier_level(w)
        values = {"received": self.received, "diagnosed": self.diagnosed, "skipped": self.skipped,
                  "window_s": w.window_s, "received_in_window": w.received, "classified_in_window": w.classified,
                  "skipped_in_window": w.skipped, "classified_rate_hz": w.classified / w.window_s,
                  "expected_rate_hz": w.received / w.window_s, "busy_fraction": w.duty,
                  "last_profile_s": recent[-1][1] if recent else "none",
                  "knowledge_base": "loaded" if self.model is not None else self.model_problem,
                  "last_skip_reason": self.last_skip_reason or "none"}
        return level, message, values


def main(argv=None) -> int:
    return run_node(DefectClassifierNode, argv)


if __name__ == "__main__":
    sys.exit(main())
