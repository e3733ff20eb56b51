"""defect_classifier: SurfaceProfile in, DefectDiagnosis out (thesis chapter 5), a thin ROS shell.

Diagnoses every profile of the configured source (measured by default; ground truth for
simulation studies) with `diagnosis.diagnose`. A profile that cannot be diagnosed (too short,
NaN, inconsistent parameters) is skipped, counted, and its reason logged and put in
`/diagnostics`; nothing is published from it.
"""
import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from planer_msgs.msg import DefectDiagnosis, SurfaceProfile
from planer_tools import contract
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from .diagnosis import DiagnosisInputError, diagnose, load_model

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
        self.model = load_model()
        self.diagnosed = 0
        self.skipped = 0
        self.last_skip_reason = ""
        self.pub = self.create_publisher(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, contract.RESULTS)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.create_subscription(SurfaceProfile, topic, self._on_profile, contract.RESULTS)
        self.create_timer(1.0, self._publish_diagnostics)

    def _on_profile(self, msg: SurfaceProfile):
        if msg.source != self.source:
            return
        p = msg.params
        radii = list(p.knife_radii_mm)
        x_mm = msg.start_position_mm + msg.sample_spacing_mm * np.arange(len(msg.heights))
        try:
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

    def _publish_diagnostics(self):
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if self.skipped else DiagnosticStatus.OK,
            name="defect_analysis: defect_classifier", hardware_id="",
            message=f"{self.diagnosed} diagnosed, {self.skipped} skipped"
                    + (f" (last: {self.last_skip_reason})" if self.skipped else ""),
            values=[KeyValue(key="diagnosed", value=str(self.diagnosed)),
                    KeyValue(key="skipped", value=str(self.skipped))])
        self.diag_pub.publish(DiagnosticArray(status=[status]))


def main(argv=None) -> int:
    return run_node(DefectClassifierNode, argv)


if __name__ == "__main__":
    sys.exit(main())
