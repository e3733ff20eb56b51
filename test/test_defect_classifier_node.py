"""defect_classifier over DDS: a defective profile is diagnosed; an unusable one is skipped and counted."""
import numpy as np
from rclpy.node import Node

from defect_analysis.classifier_node import DefectClassifierNode
from planer_msgs.msg import DefectDiagnosis, MachiningParameters, SurfaceProfile
from planer_tools import contract
from plant_sim import ecat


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
