"""defect_classifier: SurfaceProfile in, DefectDiagnosis out (thesis chapter 5), a thin ROS shell.

Diagnoses every profile of the configured source (measured by default; ground truth for
simulation studies) with `diagnosis.diagnose`. A profile that cannot be diagnosed (too short,
NaN, inconsistent parameters) is skipped, counted, and its reason logged; nothing is published from it.
Without its knowledge base (``model_path``, "" = the packaged network bank) it runs and skips every profile.

Conditioning (the model: ``conditioning.py``): the knives' run-outs are the ``measured_runouts_um``
parameter (a measurement, named by ``measured_runouts_source``, e.g. the dial gauge's readings) or else
the latched RunoutReference's; the ControllerStatus nearest before the profile's stamp says whether a
controller tracked a reference revision (compensated: the effective run-out is measured - reference +
reference_clipped_um, i.e. the clipped part when the reference is the measurement) and carries the probes'
once-per-rev estimate (vibration_amplitude_um); with ``probe_samples`` true the node also demodulates
SpindleSample's probes itself.  ``runout_error_um`` (the instrument's bound per knife) sets the detection
limit.  The knife of each mark comes from the SurfaceQuality published with the profile (same header),
waited for up to ``quality_wait_s``.  The DefectDiagnosis says what it was conditioned on.

Diagnostics: "defect_classifier: classification" (hardware_id "active-spindle", whose vibration it
diagnoses) at 1 Hz and at once on ERROR: profiles classified against profiles received per second,
skips and the last reason, the busy fraction over the last profiles (``classifier_status``).  Levels:
``planer_tools.diagnostics.classifier_level`` (ERROR without a knowledge base, WARN skipped or falling behind).
"""
import math
import sys
import time
from collections import deque

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

import numpy as np

from planer_msgs.msg import (ControllerStatus, DefectDiagnosis, RunoutReference, SpindleSample, SurfaceProfile,
                             SurfaceQuality)
from planer_tools import contract
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from . import conditioning as cond
from .classifier_status import judge_classifier
from .diagnosis import diagnose, load_model
from .profile_analysis import DiagnosisInputError

DIAGNOSTIC_TASK = "classification"   # status name "defect_classifier: classification"
HARDWARE_ID = "active-spindle"       # the spindle whose vibration it diagnoses
RECENT_PROFILES = 5                  # the busy fraction is judged over this many profiles
SOURCES = {"measured": SurfaceProfile.SOURCE_MEASURED, "ground_truth": SurfaceProfile.SOURCE_GROUND_TRUTH}
STATUS_HISTORY = 600                 # ControllerStatus kept (60 s at 10 Hz) to find the one of a profile's time
REFERENCE_HISTORY = 16               # RunoutReference revisions kept (the controller may track an older one)
PROBE_SAMPLES_KEPT = 4000            # SpindleSample probe readings kept (4 s at 1 kHz)
SAMPLES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


def _stamp_s(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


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
        self.quality_wait_s = declare(self, "quality_wait_s", 0.5, "how long a profile waits for its SurfaceQuality "
                                      "(the knife of each mark) [s]", float_range=(0.0, 10.0), read_only=True)
        probe_samples = declare(self, "probe_samples", False, "demodulate the probes of /spindle/sample (1 kHz) for "
                                "the once-per-rev amplitude", read_only=True)
        # read once: a measurement of the knives, apart from the reference the controller is given
        try:
            self.measured_runouts_um = self.declare_parameter(
                "measured_runouts_um", Parameter.Type.DOUBLE_ARRAY,
                ParameterDescriptor(description="the knives' measured run-outs [um] relative to "
                                    "measured_reference_knife, + = proud (e.g. the dial gauge's readings); unset = "
                                    "the RunoutReference's", read_only=True)).value
        except InvalidParameterTypeException:
            raise ValueError("parameter measured_runouts_um: expected a list of numbers with a decimal point, e.g. "
                             "[0.0, -12.0, -2.0, 1.0] (um, one per knife)") from None
        if self.measured_runouts_um is not None:
            self.measured_runouts_um = [float(v) for v in self.measured_runouts_um]
            if not self.measured_runouts_um or not all(math.isfinite(v) for v in self.measured_runouts_um):
                raise ValueError(f"parameter measured_runouts_um = {self.measured_runouts_um}: expected one finite "
                                 "run-out per knife [um]")
        self.measured_source = declare(self, "measured_runouts_source", "", "what measured measured_runouts_um "
                                       "(instrument, when), named in the diagnosis", read_only=True)
        self.measured_reference_knife = declare(self, "measured_reference_knife", 0, "0-based knife the measured "
                                                "run-outs are relative to (it reads 0: no error)",
                                                int_range=(0, 63), read_only=True)
        self.runout_error_um = declare(self, "runout_error_um", 0.0, "bound of each knife's error in the run-outs "
                                       "removed [um] (dial gauge: setting error + half a graduation); 0 = exact",
                                       float_range=(0.0, 100.0), read_only=True)
        self.references = {}             # revision -> RunoutReference
        self.latest_reference = None
        self.statuses = deque(maxlen=STATUS_HISTORY)
        self.probe = deque(maxlen=PROBE_SAMPLES_KEPT)   # (angle_rad, eddy_a_um, eddy_b_um)
        self.qualities = deque(maxlen=20)
        self.pending = deque()            # (monotonic arrival, SurfaceProfile)
        self.create_subscription(RunoutReference, contract.RUNOUT_REFERENCE, self._on_reference, contract.LATCHED)
        self.create_subscription(ControllerStatus, contract.CONTROLLER_STATUS, self._on_status, contract.RESULTS)
        quality_topic = contract.GROUND_TRUTH_QUALITY if self.source == SurfaceProfile.SOURCE_GROUND_TRUTH \
            else contract.SURFACE_QUALITY
        self.create_subscription(SurfaceQuality, quality_topic, self._on_quality, contract.RESULTS)
        self._sources = []
        if probe_samples:
            self._sources.append(first_source_subscription(self, SpindleSample, contract.SPINDLE_SAMPLE,
                                                           self._on_sample, SAMPLES_QOS)[1])   # one driver
        self.create_subscription(SurfaceProfile, topic, self._on_profile, contract.RESULTS)
        self.create_timer(0.05, self._flush_pending)

    def _on_reference(self, msg: RunoutReference):
        self.references[int(msg.revision)] = msg
        while len(self.references) > REFERENCE_HISTORY:
            del self.references[min(self.references)]
        self.latest_reference = msg

    def _on_status(self, msg: ControllerStatus):
        self.statuses.append(msg)

    def _on_sample(self, msg: SpindleSample):
        if msg.index_seen:
            self.probe.append((msg.angle_rad, msg.eddy_a_um, msg.eddy_b_um))

    def _on_quality(self, msg: SurfaceQuality):
        if msg.source != self.source:
            return
        self.qualities.append(msg)
        self._flush_pending()

    def _quality_of(self, msg: SurfaceProfile):
        for q in reversed(self.qualities):
            if q.header.stamp == msg.header.stamp and q.header.frame_id == msg.header.frame_id:
                return q
        return None

    def _flush_pending(self):
        """Classify the oldest pending profile once its quality has come (or waited long enough): one per call
        (the 50 ms timer takes the rest), so that between two diagnoses, which take seconds each, the executor
        gets its turn, and with it a stop signal; a node behind its profiles still stops at once."""
        if not self.pending:
            return
        arrived, msg = self.pending[0]
        quality = self._quality_of(msg)
        if quality is None and time.monotonic() - arrived < self.quality_wait_s:
            return
        self.pending.popleft()
        t0 = time.monotonic()
        try:
            self._classify(msg, quality)
        finally:
            self._recent.append((t0, time.monotonic() - t0))
        self.diagnostics.check()

    def _on_profile(self, msg: SurfaceProfile):
        if msg.source != self.source:
            return
        self.received += 1
        self.pending.append((time.monotonic(), msg))
        self._flush_pending()

    def _status_of(self, msg: SurfaceProfile):
        """The latest ControllerStatus stamped no later than the profile (any, for an unstamped profile)."""
        t = _stamp_s(msg.header.stamp)
        before = [s for s in self.statuses if t == 0 or _stamp_s(s.header.stamp) <= t]
        return before[-1] if before else None

    def _conditioning(self, msg: SurfaceProfile, quality):
        """Keyword arguments of ``diagnose`` and the message fields saying what they were."""
        status = self._status_of(msg)
        tracking = status is not None and status.mode == ControllerStatus.MODE_TRACKING
        tracked = self.references.get(int(status.reference_revision)) if tracking else None
        kwargs, runout = cond.runout_conditioning(
            int(msg.params.knife_count), tracked, self.latest_reference,
            status.reference_clipped_um if tracked is not None else None, self.measured_runouts_um,
            self.measured_source, self.measured_reference_knife, self.runout_error_um)
        fields = {"probe_source": "", "probe_amplitude_um": math.nan, **runout}
        if quality is not None:
            kwargs["quality"] = quality
        if status is not None and math.isfinite(status.vibration_amplitude_um) and status.mode in (
                ControllerStatus.MODE_TRACKING, ControllerStatus.MODE_IDENTIFYING):
            fields.update(probe_amplitude_um=float(status.vibration_amplitude_um), probe_source="controller_status")
        elif self.probe:
            a = np.asarray(self.probe, float)
            amp = cond.probe_once_per_rev_um(a[:, 0], a[:, 1], a[:, 2])
            if math.isfinite(amp):
                fields.update(probe_amplitude_um=amp, probe_source="spindle_sample")
        kwargs["probe_amplitude_um"] = fields["probe_amplitude_um"]
        return kwargs, fields

    def _classify(self, msg: SurfaceProfile, quality=None):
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
            kwargs, fields = self._conditioning(msg, quality)
            quality = kwargs.pop("quality", None)
            if quality is not None and "knife_runouts_um" in kwargs:
                kwargs["knife_of_slot"] = lambda marks: cond.knife_of_slot(marks, quality.mark_x_mm,
                                                                           quality.mark_knife)
            d = diagnose(x_mm, np.asarray(msg.heights), int(p.knife_count), p.spindle_speed_rpm, p.feed_speed_mm_s,
                         radius_mm=float(np.mean(radii)) if radii else None,
                         cutoff_mm=self.cutoff_mm or None, model=self.model, **kwargs)
        except ValueError as exc:  # DiagnosisInputError and other refusals: skip, count, say why
            self.skipped += 1
            self.last_skip_reason = str(exc)
            self.get_logger().warning(f"profile skipped: {exc}")
            return
        out = DefectDiagnosis(header=msg.header, vibration_class=d.vibration_class,
                              oscillations_per_rev=float(d.per_rev), amplitude_um=float(d.amplitude_um),
                              confidence=float(d.confidence), notes=list(d.notes),
                              removed_offset_um=[float(v) for v in d.removed_offset_um],
                              surface_amplitude_um=float(d.surface_amplitude_um),
                              raw_confidence=float(d.raw_confidence),
                              detection_limit_um=float(d.detection_limit_um), **fields)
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
        return judge_classifier(window_s=max(now - t0, 1e-6), totals=(self.received, self.diagnosed, self.skipped),
                                window=(self.received - received0, self.diagnosed - diagnosed0,
                                        self.skipped - skipped0), recent=self._recent,
                                model_loaded=self.model is not None, model_problem=self.model_problem,
                                last_skip_reason=self.last_skip_reason,
                                source_problems=[s.problem for s in self._sources])


def main(argv=None) -> int:
    return run_node(DefectClassifierNode, argv)


if __name__ == "__main__":
    sys.exit(main())
