"""planer_tools.msg_types: every planer_msgs message in the rosbags typestore, definitions as rosbag2 embeds them."""
import glob
import os

import pytest

from planer_tools import msg_types

pytestmark = pytest.mark.unit


def _msg_names():
    paths = glob.glob(os.path.join(msg_types.msg_dir(), "*.msg"))
    return sorted(os.path.splitext(os.path.basename(p))[0] for p in paths)


def test_every_planer_message_is_registered_on_top_of_jazzy():
    names = _msg_names()
    assert len(names) >= 10
    store = msg_types.typestore()
    for name in names:
        assert f"planer_msgs/msg/{name}" in store.fielddefs, name
    assert "diagnostic_msgs/msg/DiagnosticArray" in store.fielddefs
    assert "rcl_interfaces/msg/Log" in store.fielddefs
    assert msg_types.known("planer_msgs/SpindleSample") and not msg_types.known("planer_msgs/msg/Nope")


def test_msgdef_is_the_ros2msg_text_with_its_dependencies():
    text, encoding = msg_types.msgdef("planer_msgs/msg/PhotometricFrame")
    assert encoding == "ros2msg"
    first = text.split("\n=====", 1)[0]
    assert "sensor_msgs/Image" in first
    deps = [line[len("MSG: "):] for line in text.splitlines() if line.startswith("MSG: ")]
    assert "sensor_msgs/Image" in deps and "std_msgs/Header" in deps and "builtin_interfaces/Time" in deps
    assert len(deps) == len(set(deps))
    own, _ = msg_types.msgdef("planer_msgs/msg/SpindleSample")
    assert own.splitlines()[:5] == ["uint8 APPLIED_FRESH=0", "uint8 APPLIED_PREDICTED=1", "uint8 APPLIED_HELD=2",
                                    "uint8 APPLIED_ZERO=3", "uint64 sample_index"]


def test_rclpy_serialized_bytes_decode_with_the_store():
    """Bytes from rclpy (what a raw subscription hands the recorder) decode field for field with rosbags."""
    serialization = pytest.importorskip("rclpy.serialization")
    msg_mod = pytest.importorskip("planer_msgs.msg")
    sample = msg_mod.SpindleSample(sample_index=123456789, encoder_count=1999, index_seen=True, angle_rad=0.5,
                                   eddy_a_sub_um=[1.0, 2.0, 3.0], commander="/lqg_controller",
                                   applied_source=msg_mod.SpindleSample.APPLIED_PREDICTED)
    sample.stamp.sec, sample.stamp.nanosec = 17, 42
    decoded = msg_types.typestore().deserialize_cdr(serialization.serialize_message(sample),
                                                    "planer_msgs/msg/SpindleSample")
    assert decoded.sample_index == 123456789 and decoded.encoder_count == 1999 and decoded.index_seen
    assert list(decoded.eddy_a_sub_um) == [1.0, 2.0, 3.0] and decoded.commander == "/lqg_controller"
    assert (decoded.stamp.sec, decoded.stamp.nanosec) == (17, 42) and decoded.applied_source == 1


def test_the_source_tree_has_the_same_messages():
    source = os.path.join(os.path.dirname(__file__), "..", "..", "planer_msgs", "msg")
    assert sorted(msg_types.project_types(source)) == sorted(msg_types.project_types())


def test_a_folder_without_msg_files_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError):
        msg_types.project_types(str(tmp_path))
