"""defect_classifier over DDS: a defective profile is diagnosed; an unusable one is skipped and counted."""
import math

import numpy as np
from rclpy.node import Node

from defect_analysis.classifier_node import DefectClassifierNode
from planer_msgs.msg import DefectDiagnosis, MachiningParameters, SurfaceProfile
from planer_tools import contract
from plant_sim import ecat
import pytest

pytestmark = pytest.mark.graph


def _profile_msg(surface, spacing_mm=0.01, rpm=3000.0, feed=600.0, radius=75.0, knives=4):
    x, h = ecat.resample_uniform(surface, spacing_mm)
    return SurfaceProfile(source=SurfaceProfile.SOURCE_MEASURED, sample_spacing_mm=spacing_mm,
                          start_position_mm=float(x[0]), heights=h.tolist(),
                          params=MachiningParameters(knife_count=knives, knife_radii_mm=[radius] * knives,
                                                     spindle_speed_rpm=rpm, feed_speed_mm_s=feed))


def test_once_per_rev_defect_is_diagnosed_and_short_profile_skipped(ros_context, spin_nodes, wait_for):
    classifier = DefectClassifierNode(context=ros_context)
    node = Node("profile_source", context=ros_context)
    pub = node.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
    got = []
    node.create_subscription(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, got.append, contract.RESULTS)
    spin_nodes(classifier, node)
    wait_for(lambda: pub.get_subscription_count() > 0, what="classifier subscription")

    params = ecat.CuttingParams((75.0,) * 4, 600.0, 3000.0, vib_um=13.0, vib_per_rev=1.0)
    pub.publish(_profile_msg(ecat.simulate_surface(params, revs=5)))
    wait_for(lambda: got, timeout_s=20, what="a diagnosis")
    d = got[0]
    assert d.vibration_class == "once_per_rev"
    assert abs(d.oscillations_per_rev - 1.0) < 0.25
    assert 0.8 * 13.0 < d.amplitude_um < 1.2 * 13.0
    assert len(d.runout_um) == 4 and np.all(np.isfinite(d.pca_coefficients))

    short = _profile_msg(ecat.simulate_surface(ecat.CuttingParams((75.0,) * 4, 600.0, 3000.0), revs=1))
    short.heights = short.heights[:50]
    pub.publish(short)
    wait_for(lambda: classifier.skipped == 1, what="short profile skipped")
    assert "revolution" in classifier.last_skip_reason
    assert len(got) == 1  # nothing published from it
    mismatched = _profile_msg(ecat.simulate_surface(params, revs=5))
    mismatched.params.knife_radii_mm = [75.0, 75.0]
    pub.publish(mismatched)
    wait_for(lambda: classifier.skipped == 2, what="radii/knife mismatch skipped")
    assert "2 radii for 4 knives" in classifier.last_skip_reason and len(got) == 1


def test_known_runouts_let_the_node_diagnose_an_imbalance_and_say_what_it_knew(ros_context, spin_nodes, wait_for):
    """Once per revolution (4 um) plus per-knife run-outs: with the latched RunoutReference (and the marks'
    knives in the SurfaceQuality published with the profile) the node removes the run-outs and finds the
    imbalance; without the reference it says the run-outs were not known."""
    from planer_msgs.msg import ControllerStatus, RunoutReference, SurfaceQuality

    runout_um = [0.0, 3.0, 1.0, 5.0]
    params = ecat.CuttingParams(tuple(75.0 + r * 1e-3 for r in runout_um), 600.0, 3000.0, vib_um=4.0,
                                vib_per_rev=1.0, psi_rad=0.3)
    surface = ecat.simulate_surface(params, revs=5)
    table = surface.marks

    def publish_profile(pub, qpub, stamp_s):
        msg = _profile_msg(surface)
        msg.header.stamp.sec = stamp_s
        msg.header.frame_id = "workpiece"
        pub.publish(msg)
        qpub.publish(SurfaceQuality(header=msg.header, source=SurfaceProfile.SOURCE_MEASURED,
                                    mark_x_mm=table.x_mm.tolist(), mark_knife=table.knife.tolist()))

    classifier = DefectClassifierNode(context=ros_context)
    node = Node("profile_source", context=ros_context)
    pub = node.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
    qpub = node.create_publisher(SurfaceQuality, contract.SURFACE_QUALITY, contract.RESULTS)
    rpub = node.create_publisher(RunoutReference, contract.RUNOUT_REFERENCE, contract.LATCHED)
    got = []
    node.create_subscription(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, got.append, contract.RESULTS)
    spin_nodes(classifier, node)
    wait_for(lambda: pub.get_subscription_count() > 0 and qpub.get_subscription_count() > 0,
             what="classifier subscriptions")

    publish_profile(pub, qpub, 1)
    wait_for(lambda: got, timeout_s=20, what="a diagnosis without the reference")
    blind = got[0]
    assert blind.runout_reference_revision == -1 and not blind.compensation_active
    assert any("run-outs not known" in n for n in blind.notes)
    assert list(blind.removed_offset_um) == []
    assert blind.vibration_class != "once_per_rev"     # the surface alone: run-outs plus imbalance look otherwise

    rpub.publish(RunoutReference(revision=7, source=RunoutReference.SOURCE_STATIC, runout_um=runout_um,
                                 knife_position_counts=[0, 500, 1000, 1500], reference_knife=0,
                                 pulse_width_fraction=1.0))
    wait_for(lambda: classifier.latest_reference is not None, what="the latched reference")
    publish_profile(pub, qpub, 2)
    wait_for(lambda: len(got) == 2, timeout_s=20, what="a diagnosis with the reference")
    d = got[1]
    assert d.vibration_class == "once_per_rev", list(d.notes)
    assert 0.75 * 4.0 < d.amplitude_um < 1.25 * 4.0
    assert d.runout_reference_revision == 7 and not d.compensation_active
    assert sorted(d.removed_offset_um) == [0.0, 1.0, 3.0, 5.0]
    assert any("known run-outs removed (RunoutReference revision 7, uncompensated" in n for n in d.notes)
    assert any("knife of each mark from the measured marks" in n for n in d.notes)
    assert not any("run-outs not known" in n for n in d.notes)
    assert 0.0 <= d.confidence <= 1.0 and 0.0 <= d.raw_confidence <= 1.0
    assert d.probe_source == "" and np.isnan(d.probe_amplitude_um)

    # a controller tracking revision 7 (its status before the profile's stamp): compensated, nothing clipped,
    # so no offset is left to remove; its probe estimate is reported beside the surface's
    spub = node.create_publisher(ControllerStatus, contract.CONTROLLER_STATUS, contract.RESULTS)
    wait_for(lambda: spub.get_subscription_count() > 0, what="status subscription")
    status = ControllerStatus(mode=ControllerStatus.MODE_TRACKING, reference_revision=7, vibration_amplitude_um=0.05,
                              reference_clipped_um=[0.0] * 4)
    status.header.stamp.sec = 2
    spub.publish(status)
    wait_for(lambda: classifier.statuses, what="the controller status")
    publish_profile(pub, qpub, 3)
    wait_for(lambda: len(got) == 3, timeout_s=20, what="a diagnosis under compensation")
    c = got[2]
    assert c.runout_reference_revision == 7 and c.compensation_active
    assert list(c.removed_offset_um) == [0.0] * 4
    assert c.probe_source == "controller_status" and c.probe_amplitude_um == 0.05
    assert any("the probes 0.05 um" in n for n in c.notes)     # the surface shows far more: a finding


def test_with_probe_samples_the_node_demodulates_the_probes_itself(ros_context, spin_nodes, wait_for):
    """No controller status: with probe_samples the once-per-rev orbit of /spindle/sample's probes (3 um) is
    reported beside the surface's, and the surface's 13 um is a finding in the notes."""
    import math

    from rclpy.parameter import Parameter

    from planer_msgs.msg import SpindleSample

    classifier = DefectClassifierNode(context=ros_context, parameter_overrides=[Parameter("probe_samples", value=True)])
    node = Node("probe_source", context=ros_context)
    spub = node.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
    pub = node.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
    got = []
    node.create_subscription(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, got.append, contract.RESULTS)
    spin_nodes(classifier, node)
    wait_for(lambda: spub.get_subscription_count() > 0 and pub.get_subscription_count() > 0,
             what="classifier subscriptions")
    for i in range(400):   # 20 revolutions at 20 samples per revolution
        th = 2 * math.pi * (i % 20) / 20
        spub.publish(SpindleSample(sample_index=i, index_seen=True, angle_rad=th, eddy_a_um=3.0 * math.cos(th + 1.0),
                                   eddy_b_um=3.0 * math.sin(th + 1.0) + 0.5))
        if i % 20 == 19:
            wait_for(lambda: len(classifier.probe) >= i - 100, what="probe samples")
    wait_for(lambda: len(classifier.probe) >= 60, what="probe samples")
    pub.publish(_profile_msg(ecat.simulate_surface(ecat.CuttingParams((75.0,) * 4, 600.0, 3000.0, vib_um=13.0,
                                                                      vib_per_rev=1.0), revs=5)))
    wait_for(lambda: got, timeout_s=20, what="a diagnosis")
    d = got[0]
    assert d.probe_source == "spindle_sample"
    assert abs(d.probe_amplitude_um - 3.0) < 0.05
    assert d.vibration_class == "once_per_rev" and abs(d.surface_amplitude_um - 13.0) < 0.2 * 13.0
    assert any("the probes 3.00 um" in n and "worn" in n for n in d.notes)


def test_measured_runouts_apart_from_a_zero_reference_are_removed_and_bound_the_detection_limit(
        ros_context, spin_nodes, wait_for):
    """The demo's vibration step: the controller tracks a zero run-out reference (imbalance cancellation only) and
    the dial gauge's readings reach the classifier as a parameter; it removes them although nothing compensates
    the knives, names where they came from, and their +-2.5 um error sets the detection limit (2.8 um once per
    revolution on four knives): a 4 um imbalance is found, the reference's zeros would have hidden it."""
    from rclpy.parameter import Parameter

    from planer_msgs.msg import ControllerStatus, RunoutReference, SurfaceQuality

    runout_um = [0.0, 3.0, 1.0, 5.0]
    gauge_um = [0.0, 4.0, 0.0, 6.0]                   # read to 1 um, within +-2.5 um of the truth
    params = ecat.CuttingParams(tuple(75.0 + r * 1e-3 for r in runout_um), 600.0, 3000.0, vib_um=4.0,
                                vib_per_rev=1.0, psi_rad=0.3)
    surface = ecat.simulate_surface(params, revs=5)
    table = surface.marks
    classifier = DefectClassifierNode(context=ros_context, parameter_overrides=[
        Parameter("measured_runouts_um", value=gauge_um),
        Parameter("measured_runouts_source", value="dial gauge, seed 0"),
        Parameter("runout_error_um", value=2.5)])
    node = Node("profile_source", context=ros_context)
    pub = node.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
    qpub = node.create_publisher(SurfaceQuality, contract.SURFACE_QUALITY, contract.RESULTS)
    rpub = node.create_publisher(RunoutReference, contract.RUNOUT_REFERENCE, contract.LATCHED)
    spub = node.create_publisher(ControllerStatus, contract.CONTROLLER_STATUS, contract.RESULTS)
    got = []
    node.create_subscription(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, got.append, contract.RESULTS)
    spin_nodes(classifier, node)
    wait_for(lambda: pub.get_subscription_count() > 0 and qpub.get_subscription_count() > 0
             and spub.get_subscription_count() > 0, what="classifier subscriptions")
    rpub.publish(RunoutReference(revision=3, source=RunoutReference.SOURCE_STATIC, runout_um=[0.0] * 4,
                                 knife_position_counts=[0, 500, 1000, 1500], reference_knife=0,
                                 pulse_width_fraction=1.0))
    status = ControllerStatus(mode=ControllerStatus.MODE_TRACKING, reference_revision=3,
                              vibration_amplitude_um=math.nan, reference_clipped_um=[0.0] * 4)
    status.header.stamp.sec = 1
    wait_for(lambda: classifier.latest_reference is not None, what="the latched reference")
    spub.publish(status)
    wait_for(lambda: classifier.statuses, what="the controller status")
    msg = _profile_msg(surface)
    msg.header.stamp.sec = 2
    msg.header.frame_id = "workpiece"
    pub.publish(msg)
    qpub.publish(SurfaceQuality(header=msg.header, source=SurfaceProfile.SOURCE_MEASURED,
                                mark_x_mm=table.x_mm.tolist(), mark_knife=table.knife.tolist()))
    wait_for(lambda: got, timeout_s=20, what="a diagnosis")
    d = got[0]
    assert d.compensation_active and d.runout_reference_revision == 3
    assert d.runout_source == "measured run-outs (dial gauge, seed 0)" and d.runout_error_um == 2.5
    assert sorted(d.removed_offset_um) == [0.0, 0.0, 4.0, 6.0]          # the gauge's, not the reference's zeros
    assert 2.7 < d.detection_limit_um < 3.0
    assert d.vibration_class == "once_per_rev", list(d.notes)
    assert 0.75 * 4.0 < d.amplitude_um < 1.25 * 4.0
    assert any("effective = measured - reference" in n for n in d.notes)
