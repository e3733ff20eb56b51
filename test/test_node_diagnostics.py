"""/diagnostics of dps_pipeline, defect_classifier, runout_corrector and runout_reference over real DDS:
each status is "<node>: <task>" with a hardware_id and its loop rate, and a provoked fault shows at
WARN/ERROR (STALE for the pipeline once frames stop)."""
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter

from defect_analysis.classifier_node import DefectClassifierNode
from planer_msgs.msg import MachiningParameters, PhotometricFrame, RunoutReference, SurfaceProfile
from planer_tools import contract
from planer_tools import diagnostics as diag
from spindle_control.runout_reference_node import RunoutReferenceNode
from vision_ps.camera_node import image_to_msg
from vision_ps.pipeline_node import DpsPipelineNode
from vision_ps.runout_corrector_node import RunoutCorrectorNode
import pytest

pytestmark = pytest.mark.graph


class DiagProbe(Node):
    """Records (arrival time, status) of every /diagnostics status."""

    def __init__(self, context):
        super().__init__("diag_probe", context=context)
        self.seen = []
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diag, 10)

    def _on_diag(self, msg):
        now = time.monotonic()
        self.seen += [(now, s) for s in msg.status]

    def matching(self, name, level=None, after=0.0, **values):
        """Statuses under ``name`` (at ``level``) that arrived after ``after`` with these values."""
        return [s for when, s in list(self.seen) if when > after and s.name == name
                and (level is None or s.level == bytes([level]))
                and all(_values(s).get(k) == str(v) for k, v in values.items())]


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def _first(probe, wait_for, name, what, **kw):
    wait_for(lambda: probe.matching(name, **kw), timeout_s=20, what=what)
    return probe.matching(name, **kw)[0]


def _named_with_rate(status, *rate_keys):
    assert status.hardware_id, status
    values = _values(status)
    for key in rate_keys:
        assert key in values, (key, sorted(values))


def test_pipeline_reports_its_frame_rate_is_error_when_every_frame_is_skipped_then_stale(ros_context, spin_nodes,
                                                                                            wait_for):
    name = "dps_pipeline: pipeline"
    pipe = DpsPipelineNode(context=ros_context, parameter_overrides=[Parameter("height_px", value=64),
                                                                     Parameter("knife_radius_mm", value=60.0)])
    probe = DiagProbe(ros_context)
    frame_pub = probe.create_publisher(PhotometricFrame, contract.PHOTOMETRIC_FRAME, contract.SENSOR_FRAMES)
    spin_nodes(pipe, probe)
    idle = _first(probe, wait_for, name, "the pipeline's first status")
    assert idle.level == DiagnosticStatus.OK and "waiting for frames" in idle.message
    _named_with_rate(idle, "used_rate_hz", "expected_rate_hz", "frame_rate_hz", "pair_rate_hz", "busy_fraction")
    wait_for(lambda: frame_pub.get_subscription_count() > 0, what="pipeline subscription")

    sent = time.monotonic()
    for i in range(8):                              # 32-bit float images: none can be used
        frame = PhotometricFrame(image=image_to_msg(np.zeros((64, 1292), np.uint8)), frame_index=i,
                                 light_index=i % 2, px_per_mm=10.0)
        frame.image.encoding = "32FC1"
        frame_pub.publish(frame)
        time.sleep(0.02)                            # best-effort frames: a burst may lose some
    error = _first(probe, wait_for, name, "an ERROR: every frame skipped", level=diag.ERROR, after=sent)
    assert "every frame skipped" in error.message and "wrong_type" in error.message
    assert int(_values(error)["skipped_wrong_type"]) >= 2
    stale = _first(probe, wait_for, name, "STALE once the frames stop", level=diag.STALE, after=sent)
    assert "no frame for" in stale.message and int(_values(stale)["frames"]) >= 2


def _profile(heights, knives=4):
    return SurfaceProfile(source=SurfaceProfile.SOURCE_MEASURED, sample_spacing_mm=0.01, start_position_mm=0.0,
                          heights=list(heights), params=MachiningParameters(
                              knife_count=knives, knife_radii_mm=[75.0] * knives, spindle_speed_rpm=3000.0,
                              feed_speed_mm_s=600.0))


def test_classifier_without_its_knowledge_base_is_error(ros_context, spin_nodes, wait_for, tmp_path):
    missing = tmp_path / "no_such_bank.json"
    classifier = DefectClassifierNode(context=ros_context,
                                      parameter_overrides=[Parameter("model_path", value=str(missing))])
    probe = DiagProbe(ros_context)
    spin_nodes(classifier, probe)
    status = _first(probe, wait_for, "defect_classifier: classification", "the classifier's status")
    assert status.level == DiagnosticStatus.ERROR and str(missing) in status.message
    _named_with_rate(status, "classified_rate_hz", "expected_rate_hz", "busy_fraction")


def test_classifier_warns_when_it_classifies_fewer_profiles_than_arrive(ros_context, spin_nodes, wait_for):
    name = "defect_classifier: classification"
    classifier = DefectClassifierNode(context=ros_context)
    probe = DiagProbe(ros_context)
    pub = probe.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
    spin_nodes(classifier, probe)
    ok = _first(probe, wait_for, name, "the classifier's status")
    assert ok.level == DiagnosticStatus.OK, ok.message
    _named_with_rate(ok, "classified_rate_hz", "expected_rate_hz")
    wait_for(lambda: pub.get_subscription_count() > 0, what="classifier subscription")
    pub.publish(_profile(np.zeros(50)))             # far shorter than a revolution: skipped
    warn = _first(probe, wait_for, name, "a WARN for the skipped profile", level=diag.WARN)
    assert "0 of 1" in warn.message and "revolution" in warn.message
    assert _values(warn)["skipped"] == "1" and _values(warn)["received"] == "1"


def _reference(runouts, revision):
    return RunoutReference(revision=revision, source=RunoutReference.SOURCE_STATIC, runout_um=list(runouts),
                           knife_position_counts=[60, 560, 1060, 1560][:len(runouts)], reference_knife=0,
                           pulse_shape=RunoutReference.SHAPE_TRAPEZOIDAL, pulse_width_fraction=0.5, publisher="/test")


def test_corrector_is_error_without_a_usable_reference_and_warns_when_one_is_ignored(ros_context, spin_nodes,
                                                                                    wait_for):
    name = "runout_corrector: correction"
    corrector = RunoutCorrectorNode(context=ros_context)
    probe = DiagProbe(ros_context)
    pub = probe.create_publisher(RunoutReference, contract.RUNOUT_REFERENCE, contract.LATCHED)
    spin_nodes(corrector, probe)
    first = _first(probe, wait_for, name, "the corrector's status")
    assert first.level == DiagnosticStatus.OK and _values(first)["phase"] == "no_reference"
    _named_with_rate(first, "quality_rate_hz", "pass_rate_hz", "expected_pass_rate_hz")
    wait_for(lambda: pub.get_subscription_count() > 0, what="corrector subscription")

    sent = time.monotonic()
    pub.publish(_reference([0.0, -12.0, -2.0], 1))   # three run-outs for a four-knife cutterhead
    error = _first(probe, wait_for, name, "an ERROR: no usable reference", level=diag.ERROR, after=sent)
    assert "no usable reference" in error.message and "3 run-outs" in error.message

    pub.publish(_reference([0.0, -12.0, -2.0, 1.0], 2))
    _first(probe, wait_for, name, "OK with the good reference", level=diag.OK,
           phase="waiting_for_controller", after=sent)
    sent = time.monotonic()
    pub.publish(_reference([0.0, float("nan"), -2.0, 1.0], 3))
    warn = _first(probe, wait_for, name, "a WARN for the ignored reference", level=diag.WARN,
                  after=sent)
    assert "references ignored" in warn.message and "non-finite" in warn.message
    assert _values(warn)["phase"] == "waiting_for_controller"     # it keeps the good one


def test_reference_warns_while_a_parameter_change_is_refused(ros_context, spin_nodes, wait_for):
    name = "runout_reference: reference"
    node = RunoutReferenceNode(context=ros_context)
    probe = DiagProbe(ros_context)
    spin_nodes(node, probe)
    ok = _first(probe, wait_for, name, "the reference's status")
    assert ok.level == DiagnosticStatus.OK and _values(ok)["revision"] == "1"
    _named_with_rate(ok, "publish_rate_hz", "expected_rate")

    result = node.set_parameters([Parameter("runouts_um", value=[3.0, -12.0, -2.0, 1.0])])[0]
    assert not result.successful
    sent = time.monotonic()
    warn = _first(probe, wait_for, name, "a WARN for the refused change", level=diag.WARN,
                  after=sent)
    assert "refused" in warn.message and "revision 1 stays" in warn.message
    assert _values(warn)["changes_refused"] == "1"

    assert node.set_parameters([Parameter("runouts_um", value=[0.0, -10.0, -2.0, 1.0])])[0].successful
    _first(probe, wait_for, name, "OK again after a good change", level=diag.OK, revision=2,
           after=time.monotonic())
