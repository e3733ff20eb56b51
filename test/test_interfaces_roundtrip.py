"""Every planer_msgs message and action round-trips through real DDS with non-default field values."""
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy

import planer_msgs.msg
import planer_msgs.action
from planer_tools.msg_format import import_type

pytestmark = pytest.mark.graph

MESSAGE_NAMES = ["SpindleSample", "ActuatorCommand", "FeedSample", "RunoutReference", "ControllerStatus",
                 "MachiningParameters", "PhotometricFrame", "SurfaceProfile", "SurfaceQuality", "DefectDiagnosis"]

_INTS = {"uint8", "uint16", "uint32", "uint64", "int8", "int16", "int32", "int64", "octet", "byte", "char"}


def _value(field_type: str, seed: int):
    """A non-default value of a rosidl field type string (e.g. 'double', 'sequence<double>', 'double[9]')."""
    if field_type.startswith("sequence<"):
        inner = field_type[len("sequence<"):-1].split(",")[0]
        return [_value(inner, seed + i) for i in range(3)]
    if field_type.endswith("]"):
        inner, size = field_type[:-1].split("[")
        return [_value(inner, seed + i) for i in range(int(size))]
    if field_type in ("double", "float"):
        return 0.5 + seed
    if field_type in _INTS:
        return 1 + seed % 100
    if field_type == "boolean":
        return True
    if field_type.startswith("string"):
        return f"v{seed}"
    return _filled(import_type(field_type.replace("/", "/msg/", 1)), seed)


def _filled(msg_type, seed: int = 1):
    msg = msg_type()
    for i, (field, field_type) in enumerate(msg.get_fields_and_field_types().items()):
        setattr(msg, field, _value(field_type, seed + i))
    return msg


def test_filled_messages_differ_from_defaults():
    for name in MESSAGE_NAMES:
        msg_type = getattr(planer_msgs.msg, name)
        assert _filled(msg_type) != msg_type(), name


@pytest.mark.parametrize("name", MESSAGE_NAMES)
def test_message_round_trips_through_dds(name, ros_context, spin_nodes, wait_for):
    import rclpy
    msg_type = getattr(planer_msgs.msg, name)
    sent = _filled(msg_type)
    received = []
    node = rclpy.create_node(f"roundtrip_{name.lower()}", context=ros_context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(msg_type, "/test/roundtrip", received.append, qos)
    pub = node.create_publisher(msg_type, "/test/roundtrip", qos)
    spin_nodes(node)
    wait_for(lambda: pub.get_subscription_count() > 0, what="publisher to match subscription")
    pub.publish(sent)
    wait_for(lambda: received, what=f"{name} to come back")
    assert received[0] == sent


def test_identify_action_round_trips(ros_context, spin_nodes, wait_for):
    import rclpy
    from rclpy.action import ActionClient, ActionServer
    action_type = planer_msgs.action.Identify
    node = rclpy.create_node("identify_roundtrip", context=ros_context)
    goal = _filled(action_type.Goal)
    seen, feedback = [], []

    def execute(goal_handle):
        seen.append(goal_handle.request)
        goal_handle.publish_feedback(_filled(action_type.Feedback, seed=3))
        goal_handle.succeed()
        return _filled(action_type.Result, seed=7)

    server = ActionServer(node, action_type, "/test/identify", execute)
    client = ActionClient(node, action_type, "/test/identify")
    spin_nodes(node)
    wait_for(client.server_is_ready, what="Identify action server")
    sent = client.send_goal_async(goal, feedback_callback=lambda m: feedback.append(m.feedback))
    wait_for(sent.done, what="Identify goal accepted")
    result = sent.result().get_result_async()
    wait_for(result.done, what="Identify result")
    assert seen[0] == goal
    assert result.result().result == _filled(action_type.Result, seed=7)
    wait_for(lambda: feedback, what="Identify feedback")
    assert feedback[0] == _filled(action_type.Feedback, seed=3)
    client.destroy()
    server.destroy()
