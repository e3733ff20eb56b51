"""planer-record over real DDS: a simulated run into a rosbag2 MCAP bag, read back by an independent reader.

The reader is the ``mcap`` library with ``mcap_ros2``'s decoder (it decodes from the definitions embedded in
the bag, not from this project's types), plus ``metadata.yaml`` parsed as YAML.  The recorder runs as its
own process, as a user starts it.
"""
import collections
import re
import signal
import subprocess
import sys

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode

pytestmark = pytest.mark.graph

TOPIC = contract.absolute_names()   # as the graph and the bag name them

RECORD = [sys.executable, "-m", "planer_tools.record_cli"]     # the planer-record console script's module
RECORDER_NODE = "planer_record"


def _plant(context, **params):
    return SpindlePlantNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def _subscribed(node, topics):
    return all(any(i.node_name == RECORDER_NODE for i in node.get_subscriptions_info_by_topic(t)) for t in topics)


def _read_bag(out):
    """(channels by topic, decoded (topic, log_time_ns, message) in file order, metadata.yaml's bag info)."""
    (mcap_path,) = out.glob("*.mcap")
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        messages = [(ch.topic, m.log_time, d) for _, ch, m, d in reader.iter_decoded_messages(log_time_order=False)]
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return channels, messages, info


def _start(argv, env):
    return subprocess.Popen(RECORD + argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_a_simulated_run_is_recorded_whole_with_every_topic(ros_context, spin_nodes, wait_for, tmp_path, ros_env):
    samples = 3000
    out = tmp_path / "run"
    plant = _plant(ros_context, max_samples=samples, lockstep_max_speed=1.0, rpm=3000.0)
    controller = ZeroControllerNode(context=ros_context)
    expected = [TOPIC.SPINDLE_SAMPLE, TOPIC.ACTUATOR_COMMAND, TOPIC.FEED_SAMPLE, TOPIC.DIAGNOSTICS,
                TOPIC.GROUND_TRUTH_PROFILE, TOPIC.GROUND_TRUTH_QUALITY, "/rosout"]
    # --duration only ends a run that lost samples (it never reaches --count), with the summary to show it
    recorder = _start([str(out), "--all", "--count", str(samples), "--duration", "120"], ros_env)
    try:
        wait_for(lambda: _subscribed(plant, expected), timeout_s=60, what="planer-record subscribed to every topic")
        late = Node("late_publisher", context=ros_context)         # a topic that appears while recording
        note = late.create_publisher(String, "/late/note", contract.LATCHED)    # reaches a reader not matched yet
        wait_for(lambda: _subscribed(late, ["/late/note"]), timeout_s=30, what="planer-record found /late/note")
        note.publish(String(data="appeared later"))
        spin_nodes(plant, controller, late)
        stdout, stderr = recorder.communicate(timeout=240)
    finally:
        recorder.kill()
    assert recorder.returncode == 0, stderr
    assert plant.finished and plant.samples_published == samples

    summary = stdout.strip().splitlines()
    assert len(summary) == 1, stdout
    assert re.search(rf"{TOPIC.SPINDLE_SAMPLE} {samples}\b", summary[0]), summary[0]
    assert re.search(rf"sample_index 0\.\.{samples - 1}: 0 gaps, 0 missing", summary[0]), summary[0]

    channels, messages, info = _read_bag(out)
    assert set(expected) <= set(channels), sorted(channels)
    index = [m.sample_index for topic, _, m in messages if topic == TOPIC.SPINDLE_SAMPLE]
    assert index == list(range(plant.samples_published))
    counts = collections.Counter(topic for topic, _, _ in messages)
    for topic in (TOPIC.ACTUATOR_COMMAND, TOPIC.FEED_SAMPLE, TOPIC.DIAGNOSTICS, TOPIC.GROUND_TRUTH_PROFILE):
        assert counts[topic] > 0, topic
    assert [m.data for topic, _, m in messages if topic == "/late/note"] == ["appeared later"]
    stamps = [t for topic, t, _ in messages if topic == TOPIC.SPINDLE_SAMPLE]
    assert all(b >= a for a, b in zip(stamps, stamps[1:]))    # receive times, in arrival order

    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == len(messages)
    listed = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert set(listed) == set(channels)
    assert {name: t["message_count"] for name, t in listed.items()} == {t: counts[t] for t in channels}
    for name, t in listed.items():
        meta = t["topic_metadata"]
        assert meta["offered_qos_profiles"] and meta["serialization_format"] == "cdr", name
        assert meta["type_description_hash"].startswith("RIHS01_"), name
        assert yaml.safe_load(channels[name].metadata["offered_qos_profiles"]) == meta["offered_qos_profiles"]
    sample_qos = listed[TOPIC.SPINDLE_SAMPLE]["topic_metadata"]["offered_qos_profiles"]
    assert [(q["reliability"], q["durability"]) for q in sample_qos] == [("reliable", "volatile")]
    profile_qos = listed[TOPIC.GROUND_TRUTH_PROFILE]["topic_metadata"]["offered_qos_profiles"]
    assert {q["durability"] for q in profile_qos} == {"transient_local"}
    assert listed["/late/note"]["topic_metadata"]["type"] == "std_msgs/msg/String"
    assert listed[TOPIC.SPINDLE_SAMPLE]["topic_metadata"]["type"] == "planer_msgs/msg/SpindleSample"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_closes_the_bag_with_only_the_named_topics(sig, ros_context, spin_nodes, wait_for, tmp_path,
                                                            ros_env):
    out = tmp_path / "bag"
    out.mkdir()                                                  # an empty folder is written into
    plant = _plant(ros_context, lockstep_max_speed=1.0, surface_revs=0)
    controller = ZeroControllerNode(context=ros_context)
    topics = [TOPIC.SPINDLE_SAMPLE, TOPIC.DIAGNOSTICS]
    recorder = _start([str(out), "--topics", *topics, "--duration", "600"], ros_env)
    try:
        wait_for(lambda: _subscribed(plant, topics), timeout_s=60, what="planer-record subscribed")
        spin_nodes(plant, controller)
        wait_for(lambda: plant.samples_published >= 1500, timeout_s=60, what="1500 samples published")
        recorder.send_signal(sig)
        stdout, stderr = recorder.communicate(timeout=60)
    finally:
        recorder.kill()
    assert recorder.returncode == 0, stderr
    channels, messages, info = _read_bag(out)
    assert set(channels) == set(topics)
    assert info["message_count"] == len(messages) > 0
    index = [m.sample_index for topic, _, m in messages if topic == TOPIC.SPINDLE_SAMPLE]
    gaps = sum(b != a + 1 for a, b in zip(index, index[1:]))
    match = re.search(r"sample_index (\d+)\.\.(\d+): (\d+) gaps", stdout)
    assert match and (int(match[1]), int(match[2]), int(match[3])) == (index[0], index[-1], gaps), stdout
    assert f"{TOPIC.SPINDLE_SAMPLE} {len(index)}" in stdout


@pytest.mark.parametrize("argv, words", [
    (["{nonempty}", "--all"], "not empty"),
    (["{blocked}", "--all"], "does not exist"),
    (["{new}", "--topics", "/no/such/topic", "--wait-s", "0.5"], "/no/such/topic"),
    (["{new}"], "one of the arguments"),
    (["{new}", "--all", "--topics", "/x"], "not allowed"),
    (["{new}", "--all", "--duration", "nan"], "--duration"),
    (["{new}", "--all", "--count", "0"], "--count"),
    (["{new}", "--topics", "/a", "--count", "5", "--count-topic", "/b"], "--count-topic"),
])
def test_bad_input_is_one_line_and_exit_2(argv, words, tmp_path, ros_env):
    nonempty = tmp_path / "full"
    nonempty.mkdir()
    (nonempty / "keep.txt").write_text("mine\n")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder\n")
    paths = {"{nonempty}": str(nonempty), "{blocked}": str(blocker / "bag"), "{new}": str(tmp_path / "new")}
    out = subprocess.run(RECORD + [paths.get(a, a) for a in argv], env=ros_env, capture_output=True, text=True,
                         timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert lines[0].startswith("planer-record: ") and words in lines[0], lines[0]
    assert not (tmp_path / "new").exists() and sorted(p.name for p in nonempty.iterdir()) == ["keep.txt"]
