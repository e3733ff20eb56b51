"""planer_tools.bag without ROS: the bag rosbags writes, read back by the mcap library; QoS, gaps, OUT_DIR checks."""
import os

import numpy as np
import pytest
import yaml
from rosbags.interfaces import QosDurability, QosReliability

from planer_tools import bag, msg_types

pytestmark = pytest.mark.unit

INF_NS = 2**63 - 1


def _qos(reliability=1, durability=2, depth=0):
    return bag.qos_from_policies(3, depth, reliability, durability, INF_NS, INF_NS, 1, INF_NS)


def _sample(index, **fields):
    store = msg_types.typestore()
    cls = store.types["planer_msgs/msg/SpindleSample"]
    time_cls = store.types["builtin_interfaces/msg/Time"]
    defaults = dict(sample_index=index, stamp=time_cls(sec=1, nanosec=2), period_s=1e-3, encoder_count=7,
                    revolution=0, index_seen=False, angle_rad=float("nan"), eddy_a_um=0.5, eddy_b_um=-0.5,
                    eddy_a_sub_um=np.array([0.1, 0.2]), eddy_b_sub_um=np.array([], float), spindle_speed_rpm=3000.0,
                    applied_voltage_b_v=0.0,
                    applied_voltage_d_v=0.0, applied_source=0, applied_command_index=-1, commander="")
    defaults.update(fields)
    return store.serialize_cdr(cls(**defaults), "planer_msgs/msg/SpindleSample")


def test_sample_index_is_read_from_the_cdr_bytes():
    fields = msg_types.typestore().fielddefs["planer_msgs/msg/SpindleSample"][1]
    assert fields[0][0] == "sample_index"       # the byte offset read relies on it being the first field
    for index in (0, 1, 2**40 + 3, 2**64 - 1):
        assert bag.sample_index_of(_sample(index)) == index
    big = msg_types.typestore().serialize_cdr(
        msg_types.typestore().deserialize_cdr(_sample(12345), "planer_msgs/msg/SpindleSample"),
        "planer_msgs/msg/SpindleSample", little_endian=False)
    assert big[1] == 0 and bag.sample_index_of(big) == 12345


def test_index_track_counts_gaps_missing_and_out_of_order():
    track = bag.IndexTrack()
    for i in [5, 6, 7, 10, 11, 9, 11, 15]:
        track.add(i)
    assert (track.first, track.last, track.gaps, track.missing, track.out_of_order) == (5, 15, 2, 5, 2)


def test_infinite_rmw_durations_are_written_as_rosbag2_does():
    q = _qos()
    assert (q.deadline.sec, q.deadline.nsec) == (9223372036, 854775807)
    assert bag.qos_from_policies(1, 10, 2, 1, 0, 10**10, 1, 1500).lifespan == (10, 0)


def test_subscription_qos_is_compatible_with_every_publisher():
    reliable, best_effort = _qos(reliability=1), _qos(reliability=2)
    latched = _qos(durability=1, depth=100)
    sq = bag.subscription_qos([reliable, reliable], "planer_msgs/msg/SpindleSample", 5000)
    assert sq == bag.SubscriptionQos(reliable=True, transient_local=False, depth=5000)
    assert not bag.subscription_qos([reliable, best_effort], "std_msgs/msg/String", 10).reliable
    assert bag.subscription_qos([latched], "planer_msgs/msg/SurfaceProfile", 50) == bag.SubscriptionQos(True, True, 100)
    assert not bag.subscription_qos([latched, reliable], "planer_msgs/msg/SurfaceProfile", 50).transient_local
    assert bag.subscription_qos([reliable], "sensor_msgs/Image", 5000).depth == bag.LARGE_DEPTH


def test_out_dir_problems(tmp_path):
    assert bag.out_dir_problem(str(tmp_path / "new")) is None
    assert bag.out_dir_problem(str(tmp_path)) is None                 # empty: written into
    (tmp_path / "x").write_text("")
    assert "not empty" in bag.out_dir_problem(str(tmp_path))
    assert "is a file" in bag.out_dir_problem(str(tmp_path / "x"))
    assert "does not exist" in bag.out_dir_problem(str(tmp_path / "x" / "bag"))
    assert "does not exist" in bag.out_dir_problem(str(tmp_path / "no" / "bag"))


def test_a_bag_written_here_reads_back_with_the_mcap_library(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = tmp_path / "run"
    out.mkdir()                                                        # an empty folder is accepted
    writer = bag.BagWriter(str(out))
    writer.add_topic(bag.INDEXED_TOPIC, "planer_msgs/msg/SpindleSample", [_qos()])
    writer.add_topic("/rosout", "rcl_interfaces/msg/Log", [_qos(durability=1)])
    for n, index in enumerate([0, 1, 2, 5, 6]):
        writer.write(bag.INDEXED_TOPIC, _sample(index), 1_000_000_000 + n * 1_000_000)
    summary = writer.close()
    assert summary.counts == {bag.INDEXED_TOPIC: 5, "/rosout": 0}
    assert (summary.index.gaps, summary.index.missing) == (1, 2)
    line = summary.line("planer-record")
    assert "5 messages on 2 topics" in line and "1 gaps, 2 missing" in line and "\n" not in line

    assert sorted(os.listdir(out)) == ["metadata.yaml", "run.mcap"]
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["message_count"] == 5
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/rosout"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    sample_meta = topics[bag.INDEXED_TOPIC]["topic_metadata"]
    assert sample_meta["type_description_hash"] == msg_types.typestore().hash_rihs01("planer_msgs/msg/SpindleSample")

    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        assert set(channels) == {bag.INDEXED_TOPIC, "/rosout"}
        qos = yaml.safe_load(channels["/rosout"].metadata["offered_qos_profiles"])
        assert QosDurability[qos[0]["durability"].upper()] == QosDurability.TRANSIENT_LOCAL
        assert QosReliability[qos[0]["reliability"].upper()] == QosReliability.RELIABLE
        decoded = [(m.log_time, d.sample_index, list(d.eddy_a_sub_um))
                   for _, _, m, d in reader.iter_decoded_messages(topics=[bag.INDEXED_TOPIC])]
    assert decoded == [(1_000_000_000 + n * 1_000_000, i, [0.1, 0.2]) for n, i in enumerate([0, 1, 2, 5, 6])]


def test_the_writer_refuses_a_folder_that_is_not_empty(tmp_path):
    (tmp_path / "keep.txt").write_text("mine\n")
    with pytest.raises(Exception):
        bag.BagWriter(str(tmp_path))
    assert os.listdir(tmp_path) == ["keep.txt"]
