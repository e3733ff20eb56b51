"""machine_frames: the machine's fixed frames on /tf_static (tf2_msgs/TFMessage), as tf2's static broadcaster.

One message with every transform of ``planer_tools.frames.static_transforms`` (REP 103), latched: reliable,
transient local, depth 1, so a viewer or tf2 listener that starts later still gets it.  The geometry comes
from the machine's parameter files (``knife_radius_mm`` and ``cutterhead_offset_mm`` sit under ``/**``) and
the camera model (the lens distance that gives its px/mm with Appendix A's focal length); all read-only.
Stamped with the node's clock at start.
"""
import sys

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from planer_tools.frames import static_transforms
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare
from vision_ps.camera_sim import CameraConfig

TF_STATIC = "/tf_static"        # tf2's topic: absolute, one for the whole graph
TF_STATIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


def camera_distance_mm(camera: CameraConfig = CameraConfig()) -> float:
    """Lens to surface [mm] of the pinhole camera that images ``camera.px_per_mm`` with its focal length."""
    return camera.focal_px[0] / camera.px_per_mm


def transform_messages(transforms, stamp) -> list[TransformStamped]:
    out = []
    for parent, child, (x, y, z), (qx, qy, qz, qw) in transforms:
        t = TransformStamped()
        t.header.stamp, t.header.frame_id, t.child_frame_id = stamp, parent, child
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = x, y, z
        r = t.transform.rotation
        r.x, r.y, r.z, r.w = qx, qy, qz, qw
        out.append(t)
    return out


class MachineFramesNode(Node):
    def __init__(self, **kwargs):
        super().__init__("machine_frames", **kwargs)
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        self.transforms = static_transforms(
            d("knife_radius_mm", 60.0, "nominal cutting radius [mm]: the cut surface below the spindle axis"),
            d("cutterhead_offset_mm", 100.0, "camera axis downstream of the cutterhead axis [mm]"),
            d("camera_distance_mm", camera_distance_mm(), "camera lens above the cut surface [mm] (default: "
              "the distance at which Appendix A's focal length gives the camera model's px/mm)"),
            d("front_bearing_mm", 0.0, "actuator and probe plane along the spindle axis from the cutterhead [mm]"))
        self.pub = self.create_publisher(TFMessage, TF_STATIC, TF_STATIC_QOS)
        self.pub.publish(TFMessage(transforms=transform_messages(self.transforms, self.get_clock().now().to_msg())))


def main(argv=None) -> int:
    return run_node(MachineFramesNode, argv)


if __name__ == "__main__":
    sys.exit(main())
