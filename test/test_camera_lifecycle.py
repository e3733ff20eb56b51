"""dps_camera as a managed node, over its real lifecycle services (in-process, real DDS).

With autostart false it starts unconfigured; configured it is inactive: no frames while the feed runs over cut
ground truth (the ground truth is still buffered); activate publishes frames again.  A scripted machine feeds
ground truth and the feed table as in test_vision_nodes.py.
"""
import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import FeedSample, MachiningParameters, PhotometricFrame, SurfaceProfile
from planer_tools import contract
from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
from vision_ps.camera_node import DpsCameraNode

pytestmark = pytest.mark.graph

FEED_MM_S, RPM = 133.0, 1000.0
MM_PER_COUNT = 0.01
FEED_PERIOD_S = 0.01
STATUS = "dps_camera: camera"


class Machine(Node):
    """Ground-truth blocks and the feed table (scripted); the lifecycle client; counts the frames it receives."""

    def __init__(self, context):
        super().__init__("camera_operator", context=context)
        self.gt_pub = self.create_publisher(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, contract.LATCHED)
        self.feed_pub = self.create_publisher(FeedSample, contract.FEED_SAMPLE, contract.CONTROL_STREAM)
        self.frames, self.diagnostics = [], []
        self.create_subscription(PhotometricFrame, contract.PHOTOMETRIC_FRAME, self.frames.append,
                                 contract.SENSOR_FRAMES)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, lambda m: self.diagnostics.extend(
            st for st in m.status if st.name == STATUS), 10)
        self.get_state = self.create_client(GetState, "/dps_camera/get_state")
        self.change_state = self.create_client(ChangeState, "/dps_camera/change_state")

    def publish_ground_truth(self, revs=13):
        surf = simulate_surface(CuttingParams((60.0,) * 4, FEED_MM_S, RPM), revs=revs,
                                knife_angles_rad=[0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
        x, h = resample_uniform(surf, 0.005)
        params = MachiningParameters(knife_count=4, knife_radii_mm=[60.0] * 4, spindle_speed_rpm=RPM,
                                     feed_speed_mm_s=FEED_MM_S)
        self.gt_pub.publish(SurfaceProfile(source=SurfaceProfile.SOURCE_GROUND_TRUTH, sample_spacing_mm=0.005,
                                           start_position_mm=float(x[0]), heights=(h - h.min()).tolist(),
                                           params=params))

    def publish_feed(self, k: int):
        t = k * FEED_PERIOD_S
        pos = FEED_MM_S * t
        msg = FeedSample(sample_index=k, position_counts=int(pos / MM_PER_COUNT), position_mm=pos,
                         speed_mm_s=FEED_MM_S, mm_per_count=MM_PER_COUNT)
        msg.stamp.sec, msg.stamp.nanosec = int(t), int(round((t - int(t)) * 1e9)) % 1_000_000_000
        self.feed_pub.publish(msg)


def _call(wait_for, client, request):
    wait_for(client.service_is_ready, what=client.srv_name)
    future = client.call_async(request)
    wait_for(future.done, timeout_s=10, what=f"answer of {client.srv_name}")
    return future.result()


def _state(m, wait_for) -> str:
    return _call(wait_for, m.get_state, GetState.Request()).current_state.label


def _transition(m, wait_for, label: str) -> bool:
    return _call(wait_for, m.change_state, ChangeState.Request(transition=Transition(label=label))).success


def _run_table(m, camera, wait_for, ks):
    for k in ks:
        m.publish_feed(k)
    wait_for(lambda: camera._feed is not None and camera._feed.sample_index == ks[-1], timeout_s=30,
             what=f"feed sample {ks[-1]} at the camera")


def _camera(ros_context, **params):
    return DpsCameraNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in ({"autostart": False, "height_px": 128} | params).items()])


def test_inactive_publishes_no_frames_and_activate_publishes_them(ros_context, spin_nodes, wait_for):
    camera, m = _camera(ros_context), Machine(ros_context)
    spin_nodes(camera, m)
    assert _state(m, wait_for) == "unconfigured" and camera.frame_source is None
    assert _transition(m, wait_for, "configure") and _state(m, wait_for) == "inactive"
    wait_for(lambda: m.gt_pub.get_subscription_count() > 0 and m.feed_pub.get_subscription_count() > 0
             and camera.pub.get_subscription_count() > 0, timeout_s=10, what="discovery")
    m.publish_ground_truth()
    wait_for(lambda: camera.ground_truth_profiles == 1, what="the ground truth buffered while inactive")

    # the table runs to 140 mm: frames are due from ~128 mm (52 mm field of view, 100 mm downstream)
    end = int(140.0 / FEED_MM_S / FEED_PERIOD_S)
    _run_table(m, camera, wait_for, list(range(end + 1)))
    assert camera.frames_published == 0 and not m.frames

    def inactive_reported():
        return any({kv.key: kv.value for kv in st.values}.get("lifecycle_state") == "inactive"
                   for st in m.diagnostics)
    wait_for(inactive_reported, timeout_s=10, what="an 'inactive' diagnostic")
    status = next(st for st in m.diagnostics if st.message.startswith("inactive"))
    assert status.level == status.OK and status.hardware_id == "dps-camera-sim"

    assert _transition(m, wait_for, "activate") and _state(m, wait_for) == "active"
    stop = int(166.0 / FEED_MM_S / FEED_PERIOD_S)
    _run_table(m, camera, wait_for, list(range(end + 1, stop + 1)))
    wait_for(lambda: len(m.frames) >= 3, timeout_s=30, what="frames after activate")
    first = min(f.feed_encoder_count for f in m.frames)
    assert first * MM_PER_COUNT >= 140.0 - 1.0         # none from the inactive stretch

    assert _transition(m, wait_for, "deactivate") and _transition(m, wait_for, "cleanup")
    assert _state(m, wait_for) == "unconfigured" and camera.frame_source is None


def test_a_bad_parameter_is_refused_at_configure_and_autostart_is_read_only(ros_context, spin_nodes, wait_for):
    with pytest.raises(ValueError, match="cutterhead_offset_mm"):
        DpsCameraNode(context=ros_context, parameter_overrides=[Parameter("cutterhead_offset_mm", value=10.0)])
    camera, m = _camera(ros_context, cutterhead_offset_mm=10.0), Machine(ros_context)
    spin_nodes(camera, m)
    assert not _transition(m, wait_for, "configure")
    assert _state(m, wait_for) == "unconfigured" and camera.frame_source is None
    result = camera.set_parameters([Parameter("autostart", value=True)])[0]
    assert not result.successful and "read-only" in result.reason
