"""replay of rosbag2 bags: the samples' clock, recorded bytes and QoS, refusals, and a controller answering a
replayed run exactly as it answered the live one."""
import os
import shutil
import subprocess
import sys
import time

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from builtin_interfaces.msg import Time
from std_msgs.msg import Header
from planer_msgs.msg import ActuatorCommand, FeedSample, RunoutReference, SpindleSample
from planer_tools import contract
from planer_tools.msg_types import typestore
from plant_sim.bag_replay import BagError, is_bag, read_bag
from plant_sim.replay_node import DRIVER_TOPICS, ReplayNode, sample_stamp_s
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode

pytestmark = pytest.mark.graph

SAMPLE, FEED, COMMAND, REFERENCE = (contract.absolute(t) for t in (contract.SPINDLE_SAMPLE, contract.FEED_SAMPLE,
                                                                  contract.ACTUATOR_COMMAND, contract.RUNOUT_REFERENCE))
TYPES = {SAMPLE: "planer_msgs/msg/SpindleSample", FEED: "planer_msgs/msg/FeedSample",
         COMMAND: "planer_msgs/msg/ActuatorCommand", REFERENCE: "planer_msgs/msg/RunoutReference"}
_INF = QosTime(2147483647, 4294967295)


def _offered(reliable=True, transient_local=False) -> Qos:
    """As rosbag2 records a publisher's offer from the graph: no history, depth 0."""
    return Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE, _INF, _INF,
               QosLiveliness.AUTOMATIC, _INF, False)


def write_bag(path, rows, offered=None):
    """A rosbag2 bag (MCAP, version 9) of (topic, log time ns, serialized bytes) rows."""
    offered = offered or {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for topic, log_ns, data in rows:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, TYPES[topic], typestore=typestore(),
                                                offered_qos_profiles=[offered.get(topic, _offered())])
            w.write(conns[topic], log_ns, data)
    return path


def _stamp(t_s: float) -> Time:
    return Time(sec=int(t_s), nanosec=int(round((t_s - int(t_s)) * 1e9)))


def _sample(k: int, t0_s=7.0) -> SpindleSample:
    return SpindleSample(header=Header(stamp=_stamp(t0_s + 1e-3 * k)), sample_index=k,
                         period_s=1e-3, encoder_count=(7 * k) % 2000,
                         eddy_a_um=0.01 * k, eddy_b_um=-0.02 * k, spindle_speed_rpm=3000.0, commander="")


def _rows(n=100, log_step_ns=100_000):
    """Samples 1 ms apart on their stamps but logged 0.1 ms apart; a feed sample after every 10th; commands."""
    rows, t = [], 10**9
    for k in range(n):
        rows.append((SAMPLE, t, serialize_message(_sample(k))))
        if k % 10 == 0:
            feed = FeedSample(header=Header(stamp=_stamp(7.0 + 1e-3 * k)), sample_index=k)
            rows.append((FEED, t + 1, serialize_message(feed)))
        rows.append((COMMAND, t + 2, serialize_message(ActuatorCommand(sample_index=k, voltage_d_v=0.5 * k))))
        t += log_step_ns
    return rows


def _read(path, topics=None):
    return read_bag(path, topics, default_topics=DRIVER_TOPICS, clock_topic=SAMPLE, stamp_s=sample_stamp_s)


def test_a_bag_plays_on_the_samples_stamps_with_the_recorded_bytes(tmp_path):
    rows = _rows()
    bag = _read(write_bag(tmp_path / "bag", rows))
    assert set(bag.topics) == {SAMPLE, FEED} and bag.clock == f"{SAMPLE} stamp"       # the driver topics
    samples = [m for m in bag.messages if m.topic == SAMPLE]
    assert [m.data for m in samples] == [d for t, _, d in rows if t == SAMPLE]          # bytes as recorded
    assert [m.time_s for m in samples] == pytest.approx([7.0 + 1e-3 * k for k in range(100)], abs=1e-9)
    feed = [m for m in bag.messages if m.topic == FEED]
    assert [m.time_s for m in feed] == pytest.approx([7.0 + 1e-3 * k for k in range(0, 100, 10)], abs=1e-9)
    assert bag.period_s == pytest.approx(1e-3) and sum(m.counted for m in bag.messages) == 100
    q = bag.topics[SAMPLE].qos
    assert (q.reliable, q.transient_local, q.keep_all, q.depth) == (True, False, None, None)
    every = _read(tmp_path / "bag", ["all"])
    assert set(every.topics) == {SAMPLE, FEED, COMMAND} and len(every.messages) == len(rows)
    assert [m.topic for m in every.messages] == [t for t, _, _ in rows]                 # log order kept
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    assert is_bag(tmp_path / "bag") and is_bag(mcap) and len(_read(mcap).messages) == 110


def test_without_samples_a_bag_plays_on_its_log_time(tmp_path):
    rows = [(FEED, 10**9 + k * 10**7, serialize_message(FeedSample(sample_index=k))) for k in range(20)]
    bag = _read(write_bag(tmp_path / "bag", rows))
    assert bag.clock == "log time" and bag.period_s == pytest.approx(0.01)
    assert [m.time_s for m in bag.messages] == pytest.approx([1.0 + 0.01 * k for k in range(20)])
    with pytest.raises(BagError, match="none of the driver topics"):
        _read(write_bag(tmp_path / "cmd", [(COMMAND, 10**9, serialize_message(ActuatorCommand()))]))


def _refusal(ros_env, path, *params):
    out = subprocess.run(["replay", "--ros-args", "-p", f"log_path:={path}", *params], env=ros_env,
                         capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and str(path) in lines[0], out.stderr
    return lines[0]


def test_broken_bags_and_unknown_topics_are_refused_with_one_line(tmp_path, ros_env):
    good = write_bag(tmp_path / "good", _rows(300))
    mcap = next(good.glob("*.mcap"))
    assert "topic /nope not in the bag" in _refusal(ros_env, good, "-p", "topics:=[/nope]")
    cut = tmp_path / "cut"
    shutil.copytree(good, cut)
    data = (cut / mcap.name).read_bytes()
    (cut / mcap.name).write_bytes(data[:len(data) // 2])
    assert "cut off or corrupt" in _refusal(ros_env, cut)
    assert "cut off or corrupt" in _refusal(ros_env, cut / mcap.name)
    bare = tmp_path / "bare"
    shutil.copytree(good, bare)
    (bare / "metadata.yaml").unlink()
    assert "no metadata.yaml" in _refusal(ros_env, bare)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(os.urandom(4096))
    assert "cut off or corrupt" in _refusal(ros_env, garbage)


V1_SAMPLE = """uint64 sample_index
builtin_interfaces/Time stamp
float64 period_s
"""


def test_a_bag_of_the_v1_message_layout_is_refused_naming_the_layout(tmp_path, ros_env):
    v1 = get_typestore(Stores.ROS2_JAZZY)
    v1.register(get_types_from_msg(V1_SAMPLE, TYPES[SAMPLE]))
    text, _ = v1.generate_msgdef(TYPES[SAMPLE], ros_version=2)
    old = tmp_path / "v1"
    with Writer(old, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(SAMPLE, TYPES[SAMPLE], msgdef=text, rihs01=v1.hash_rihs01(TYPES[SAMPLE]),
                                offered_qos_profiles=[_offered()])
        w.write(conn, 10**9, bytes(4) + (7).to_bytes(8, "little") + bytes(16))
    with pytest.raises(BagError, match="planer_msgs v1 .*; expected planer_msgs v2"):
        _read(old)
    line = _refusal(ros_env, old)
    assert "/spindle/sample (planer_msgs/msg/SpindleSample) was recorded in the message layout planer_msgs v1" in line


class Listener(Node):
    def __init__(self, context):
        super().__init__("bag_listener", context=context)
        self.samples, self.references = [], []
        self.create_subscription(SpindleSample, SAMPLE, self.samples.append,
                                 contract.with_depth(contract.CONTROL_STREAM, 5000))
        self.create_subscription(RunoutReference, REFERENCE, self.references.append, contract.LATCHED)


def test_replay_publishes_the_recorded_bytes_with_the_recorded_qos(ros_context, spin_nodes, wait_for, tmp_path):
    ref = RunoutReference(revision=3, runout_um=[0.0, 1.0, 2.0, 3.0], publisher="/runout_reference")
    rows = [(REFERENCE, 10**9 - 5, serialize_message(ref))] + [r for r in _rows(400) if r[0] == SAMPLE]
    bag = write_bag(tmp_path / "bag", rows, {REFERENCE: _offered(transient_local=True)})
    replay = ReplayNode(context=ros_context, parameter_overrides=[
        Parameter("log_path", value=str(bag)), Parameter("topics", value="all"), Parameter("rate_factor", value=2.0),
        Parameter("wait_for_subscribers", value=1)])
    q = replay._bag_pubs[REFERENCE].qos_profile
    assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL and q.depth == 1                    # recorded + contract
    q = replay._bag_pubs[SAMPLE].qos_profile
    assert q.reliability == ReliabilityPolicy.RELIABLE and q.depth == contract.CONTROL_STREAM.depth
    assert replay._judge(False)[2]["expected_rate_hz"] == pytest.approx(2000.0)
    listen = Listener(ros_context)
    spin_nodes(replay, listen)
    wait_for(lambda: replay.finished, timeout_s=30, what="the bag played")
    wait_for(lambda: len(listen.samples) == 400 and listen.references, timeout_s=10, what="every message")
    # the same messages (not the same bytes: rmw leaves the padding after an empty sequence uninitialised)
    assert listen.samples == [deserialize_message(d, SpindleSample) for t, _, d in rows if t == SAMPLE]
    assert listen.references[-1].revision == 3 and list(listen.references[-1].runout_um) == [0.0, 1.0, 2.0, 3.0]


def test_a_looped_bag_plays_again_as_recorded(ros_context, spin_nodes, wait_for, tmp_path):
    bag = write_bag(tmp_path / "bag", [r for r in _rows(50) if r[0] == SAMPLE])
    replay = ReplayNode(context=ros_context, parameter_overrides=[
        Parameter("log_path", value=str(bag)), Parameter("loop", value=True), Parameter("rate_factor", value=4.0),
        Parameter("wait_for_subscribers", value=1)])
    listen = Listener(ros_context)
    spin_nodes(replay, listen)
    wait_for(lambda: len(listen.samples) >= 120, timeout_s=30, what="two and a half passes")
    assert [m.sample_index for m in listen.samples[:120]] == (list(range(50)) * 3)[:120]
    assert replay.loops >= 2 and not replay.finished


# --------------------------------------------------------------------------------- live run, then its replay
RPM = 1000.0
LIVE_SAMPLES = 3000
RATE_FACTOR = 0.25      # 250 samples/s: the controller (about 1 ms a sample here) answers nearly every one


@pytest.fixture(scope="module")
def rig_model():
    from planer_bringup.scenarios import identify_on_machine
    return identify_on_machine("rig", seed=0)


class Tap(Node):
    """Records what passes: samples (as received, with the receive time) and the controller's commands."""

    def __init__(self, context):
        super().__init__("tap", context=context)
        self.samples, self.commands = [], []
        deep = contract.with_depth(contract.CONTROL_STREAM, 10_000)
        self.create_subscription(SpindleSample, SAMPLE, lambda m: self.samples.append((time.time_ns(), m)), deep)
        self.create_subscription(ActuatorCommand, COMMAND, self.commands.append, deep)


def _controller(ctx, rig_model):
    ctl = LqgControllerNode(context=ctx, parameter_overrides=[Parameter("rpm", value=RPM),
                                                              Parameter("watchdog_clock", value="none")])
    ctl.controller.set_model(rig_model.model, rig_model.inter_sample)
    ctl.controller.prepare_speed(RPM)
    return ctl


def _with_reference(ctx, spin_nodes, wait_for, rig_model, tap):
    """Controller and reference up, the reference queued before any sample (it is switched in at a revolution
    boundary the samples show): the answers then depend on the samples alone."""
    ctl = _controller(ctx, rig_model)
    spinner = spin_nodes(ctl, RunoutReferenceNode(context=ctx), tap)
    wait_for(lambda: ctl.controller.pending_reference is not None, timeout_s=20, what="the reference queued")
    return ctl, spinner


def _plant(ctx, samples):
    return SpindlePlantNode(context=ctx, parameter_overrides=[
        Parameter("rpm", value=RPM), Parameter("surface_revs", value=0), Parameter("max_samples", value=samples),
        Parameter("seed", value=5), Parameter("lockstep_timeout_s", value=2.0)])


def _live_answers(plant, ctl, live, wait_for, samples):
    wait_for(lambda: plant.finished and len(live.samples) >= samples and len(live.commands) >= samples,
             timeout_s=60, what="the live lock-step run")
    assert plant.missed == 0 and ctl.caught_up == 0          # lock-step: every sample answered in turn
    assert [m.sample_index for _, m in live.samples] == list(range(samples))
    answers = {c.sample_index: (c.voltage_b_v, c.voltage_d_v) for c in live.commands}
    assert max(abs(d) for _, d in answers.values()) > 1.0          # the controller is really tracking
    return answers


def _replayed_answers_match(bag, live_answers, samples, ros_context, spin_nodes, wait_for, rig_model, ros_env):
    """``replay`` of the bag into a fresh controller (same model and reference) answers as the live one did."""
    tap = Tap(ros_context)
    fresh, _ = _with_reference(ros_context, spin_nodes, wait_for, rig_model, tap)
    # its own process (and interpreter lock), as on a rig: the pace is the bag's, not the test's threads'
    replay = subprocess.run(["replay", "--ros-args", "-p", f"log_path:={bag}", "-p", f"rate_factor:={RATE_FACTOR}",
                             "-p", "wait_for_subscribers:=2"],             # the controller and the tap
                            env=ros_env, capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stderr
    wait_for(lambda: tap.commands and tap.commands[-1].sample_index == samples - 1, timeout_s=20,
             what="the answer to the last sample")
    answered = {c.sample_index: (c.voltage_b_v, c.voltage_d_v) for c in tap.commands}
    assert len(tap.commands) == len(answered) and set(answered) <= set(live_answers)
    print(f"replayed controller answered {len(answered)} of {samples} samples "
          f"(caught up on {fresh.caught_up})", file=sys.stderr)
    worst = max(max(abs(b - live_answers[k][0]), abs(d - live_answers[k][1])) for k, (b, d) in answered.items())
    assert worst <= 1e-9, worst
    assert len(answered) >= 0.95 * samples


@pytest.mark.realtime
def test_a_replayed_run_gets_the_live_runs_answers(ros_context, spin_nodes, wait_for, tmp_path, rig_model,
                                                   ros_env):
    live = Tap(ros_context)
    ctl, graph = _with_reference(ros_context, spin_nodes, wait_for, rig_model, live)
    plant = _plant(ros_context, LIVE_SAMPLES)
    driver = spin_nodes(plant)
    live_answers = _live_answers(plant, ctl, live, wait_for, LIVE_SAMPLES)
    bag = write_bag(tmp_path / "live", [(SAMPLE, t, serialize_message(m)) for t, m in live.samples])
    driver.stop()
    graph.stop()             # the live controller, reference and tap gone before the fresh ones start
    _replayed_answers_match(bag, live_answers, LIVE_SAMPLES, ros_context, spin_nodes, wait_for, rig_model, ros_env)


@pytest.mark.realtime
def test_a_run_recorded_by_planer_record_replays_with_the_same_answers(ros_context, spin_nodes, wait_for, tmp_path,
                                                                       rig_model, ros_env):
    samples, out = 2000, tmp_path / "recorded"
    live = Tap(ros_context)
    ctl, graph = _with_reference(ros_context, spin_nodes, wait_for, rig_model, live)
    plant = _plant(ros_context, samples)          # its publishers on the graph, not yet spun: no sample yet
    recorder = subprocess.Popen([sys.executable, "-m", "planer_tools.record_cli", str(out), "--topics", SAMPLE,
                                 COMMAND, "--count", str(samples), "--quiet"], env=ros_env,
                                stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: plant.sample_pub.get_subscription_count() >= 2 and ctl.cmd_pub.get_subscription_count() >= 3,
                 timeout_s=30, what="planer-record subscribed")
        time.sleep(0.5)          # the recorder's side of the match too (DDS matches one side at a time)
        spin_nodes(plant)
        live_answers = _live_answers(plant, ctl, live, wait_for, samples)
        _, err = recorder.communicate(timeout=60)
    finally:
        recorder.kill()
    assert recorder.returncode == 0, err
    graph.stop()
    bag = _read(out, [SAMPLE, COMMAND])
    recorded = [deserialize_message(m.data, SpindleSample) for m in bag.messages if m.topic == SAMPLE]
    assert [m.sample_index for m in recorded] == list(range(samples))        # every sample, in order
    commands = [deserialize_message(m.data, ActuatorCommand) for m in bag.messages if m.topic == COMMAND]
    assert {c.sample_index: (c.voltage_b_v, c.voltage_d_v) for c in commands}.items() <= live_answers.items()
    _replayed_answers_match(out, live_answers, samples, ros_context, spin_nodes, wait_for, rig_model, ros_env)
