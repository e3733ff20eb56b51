"""machine_frames on /tf_static: one latched TFMessage with the fixed frames from the machine's files; the
stamped messages carry those frames."""
import subprocess
from pathlib import Path

import pytest
from rclpy.node import Node
from tf2_msgs.msg import TFMessage

from planer_bringup.machine_frames_node import TF_STATIC, TF_STATIC_QOS, MachineFramesNode, camera_distance_mm
from planer_tools import frames

pytestmark = pytest.mark.graph

CONFIG = Path(__file__).resolve().parents[1] / "src" / "planer_bringup" / "config"


def test_a_late_subscriber_gets_every_fixed_frame_from_the_machine_files(ros_context, spin_nodes, wait_for):
    args = ["--ros-args", "--params-file", str(CONFIG / "table_8_7_machine.yaml"),
            "--params-file", str(CONFIG / "camera.yaml")]
    node = MachineFramesNode(context=ros_context, cli_args=args)
    spin_nodes(node)
    got = []
    late = Node("tf_listener", context=ros_context)
    late.create_subscription(TFMessage, TF_STATIC, got.append, TF_STATIC_QOS)
    spin_nodes(late)
    wait_for(lambda: got, timeout_s=20, what="the latched /tf_static")
    t = {tf.child_frame_id: tf for tf in got[0].transforms}
    assert {(tf.header.frame_id, c) for c, tf in t.items()} == {
        (frames.CUTTERHEAD, frames.ACTUATOR), (frames.ACTUATOR, frames.SENSOR),
        (frames.CUTTERHEAD, frames.WORKPIECE), (frames.WORKPIECE, frames.CAMERA_OPTICAL)}
    assert t[frames.WORKPIECE].transform.translation.z == pytest.approx(-0.060)      # knife_radius_mm 60
    cam = t[frames.CAMERA_OPTICAL].transform.translation
    assert (cam.x, cam.z) == pytest.approx((0.150, camera_distance_mm() * 1e-3))     # camera.yaml's 150 mm
    assert camera_distance_mm() == pytest.approx(185.2, abs=0.1)      # 4602.48 px / 24.85 px/mm


def test_bad_geometry_is_one_line_and_exit_2(ros_env):
    out = subprocess.run(["machine_frames", "--ros-args", "-p", "knife_radius_mm:=-1.0"], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.strip() == (
        "MachineFramesNode: knife_radius_mm = -1.0: expected a positive length in mm"), out.stderr
