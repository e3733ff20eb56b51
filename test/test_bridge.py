"""planer-bridge: a real WebSocket client (Foxglove protocol) gets live SpindleSample CDR from the running plant.

The bridge runs as its own process on loopback; the plant and zero_controller run in the test over DDS.
"""
import asyncio
import json
import select
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest
import websockets
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosbags.typesys import get_types_from_msg

from planer_msgs.msg import SpindleSample
from std_msgs.msg import String
from planer_tools import bridge, bridge_cli, contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode

pytestmark = pytest.mark.graph

# how long an awaited frame or graph change may take: generous, for a loaded machine (the test is what arrives,
# not how fast)
WAIT_S = 120.0

SUBPROTOCOL = "foxglove.sdk.v1"
SEPARATOR = "=" * 80
MESSAGE_DATA = 0x01   # server binary opcode: subscription id u32 LE, log time u64 LE, payload
SUBSCRIPTION_ID = 42
LATE_TOPIC, LATE_ID = "/bridge_test/latched", 43
BRIDGE_NODE = "planer_bridge"


def _start_bridge(env, *args):
    return subprocess.Popen([sys.executable, "-m", "planer_tools.bridge_cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _serving_port(proc, timeout_s=60.0) -> int:
    """The port from the bridge's "serving on ws://HOST:PORT" line."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline() if ready else ""
    assert "serving on ws://127.0.0.1:" in line, f"bridge did not start: {line!r} {proc.poll()}"
    return int(line.split("ws://127.0.0.1:")[1].split()[0])


def _listening_addresses(port: int) -> set:
    """Local addresses (hex, as /proc/net/tcp writes them) of the sockets listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for row in f.read().splitlines()[1:]:
                local, state = row.split()[1], row.split()[3]
                address, port_hex = local.split(":")
                if state == "0A" and int(port_hex, 16) == port:
                    found.add(address)
    return found


def _stop(proc) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"bridge did not stop on SIGTERM: {err[-2000:]}")
    return proc.returncode, err


async def _until(predicate, what, timeout_s=WAIT_S):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
        await asyncio.sleep(0.02)


def _bridge_subscribes(node, topic) -> bool:
    return any(i.node_name == BRIDGE_NODE for i in node.get_subscriptions_info_by_topic(topic))


async def _recv(ws, deadline, what):
    try:
        return await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
    except TimeoutError:
        pytest.fail(f"timed out waiting for {what}")


async def _advertised(ws, topic, timeout_s=WAIT_S) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        frame = await _recv(ws, deadline, f"the advertise of {topic}")
        if isinstance(frame, str):
            message = json.loads(frame)
            for channel in message.get("channels", []) if message["op"] == "advertise" else []:
                if channel["topic"] == topic:
                    return channel


async def _payload(ws, subscription_id, timeout_s=WAIT_S) -> bytes:
    deadline = time.monotonic() + timeout_s
    while True:
        frame = await _recv(ws, deadline, f"a message on subscription {subscription_id}")
        if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA and struct.unpack_from("<I", frame, 1)[0] == \
                subscription_id:
            return frame[13:]


async def _samples(ws, count, timeout_s=WAIT_S) -> list:
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count:
        frame = await _recv(ws, deadline, f"{count} spindle samples (got {len(got)})")
        if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
            subscription_id, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            got.append((subscription_id, log_time_ns, deserialize_message(frame[13:], SpindleSample)))
    return got


class Recorder(Node):
    def __init__(self, context):
        super().__init__("bridge_test_recorder", context=context)
        self.samples = {}
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE,
                                 lambda s: self.samples.__setitem__(s.sample_index, s),
                                 contract.with_depth(contract.CONTROL_STREAM, 5000))


def test_a_websocket_client_gets_live_spindle_samples_as_cdr(ros_context, spin_nodes, ros_env):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("lockstep_max_speed", value=1.0), Parameter("surface_revs", value=0)])
    recorder = Recorder(ros_context)
    spin_nodes(plant, ZeroControllerNode(context=ros_context), recorder)
    proc = _start_bridge(ros_env, "--port", "0")
    try:
        port = _serving_port(proc)
        assert _listening_addresses(port) == {"0100007F"}     # 127.0.0.1 only, by default
        asyncio.run(_watch(port, recorder))
    finally:
        code, err = _stop(proc)
    assert code == 0 and "Traceback" not in err, err[-2000:]


async def _watch(port, recorder):
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        channel = await _advertised(ws, contract.absolute(contract.SPINDLE_SAMPLE))
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
        assert channel["schemaName"] == "planer_msgs/msg/SpindleSample"
        schema = channel["schema"]
        own, *dependencies = schema.split(SEPARATOR + "\n")
        assert "float64 eddy_a_um" in own.splitlines()
        assert any(d.startswith("MSG: builtin_interfaces/Time\n") for d in dependencies)
        parsed = get_types_from_msg(schema, channel["schemaName"])
        assert "builtin_interfaces/msg/Time" in parsed
        assert "eddy_a_um" in [name for name, _ in parsed[channel["schemaName"]][1]]

        assert not _bridge_subscribes(recorder, contract.SPINDLE_SAMPLE)     # nobody watches yet
        await ws.send(json.dumps({"op": "subscribe",
                                  "subscriptions": [{"id": SUBSCRIPTION_ID, "channelId": channel["id"]}]}))
        await _until(lambda: _bridge_subscribes(recorder, contract.SPINDLE_SAMPLE), "the bridge's ROS subscription")
        received = await _samples(ws, 50)
        assert {sid for sid, _, _ in received} == {SUBSCRIPTION_ID}
        indices = [s.sample_index for _, _, s in received]
        assert indices == sorted(set(indices))                                # in order, none twice
        now_ns = time.time_ns()
        assert all(abs(now_ns - t) < 600e9 for _, t, _ in received)       # receive times in ns
        last = received[-1][2]
        await _until(lambda: last.sample_index in recorder.samples, "the recorder to see the same sample")
        assert repr(last) == repr(recorder.samples[last.sample_index])   # the live sample (repr: NaN equals NaN)

        await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [SUBSCRIPTION_ID]}))
        await _until(lambda: not _bridge_subscribes(recorder, contract.SPINDLE_SAMPLE),
                     "the bridge to leave the topic once nobody watches")

        latched = recorder.create_publisher(String, LATE_TOPIC, contract.LATCHED)   # appears after the connect
        latched.publish(String(data="kept"))
        channel = await _advertised(ws, LATE_TOPIC)
        assert channel["schemaName"] == "std_msgs/msg/String" and channel["schema"] == "string data\n"
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": LATE_ID, "channelId": channel["id"]}]}))
        payload = await _payload(ws, LATE_ID)
        assert deserialize_message(payload, String).data == "kept"     # published before: transient local matched


def test_a_port_in_use_is_one_line_and_exit_2(ros_env):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        proc = _start_bridge(ros_env, "--port", str(taken.getsockname()[1]))
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, (out, err)
    assert err.count("\n") == 1 and err.startswith("planer-bridge: cannot listen on 127.0.0.1:")
    assert "in use" in err


@pytest.mark.parametrize("argv", [["--topics", "spindle/sample"], ["--port", "70000"], ["--port", "x"]])
def test_bad_arguments_are_one_line_and_exit_2(argv, capsys):
    try:
        code = bridge_cli.main(argv)
    except SystemExit as exc:          # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("planer-bridge: ")


def test_the_default_bind_is_loopback():
    args = bridge_cli._parser().parse_args([])
    assert (args.host, args.port, bridge.DEFAULT_HOST) == ("127.0.0.1", 8765, "127.0.0.1")


def test_channels_follow_the_graph():
    graph = [("/spindle/sample", ["planer_msgs/msg/SpindleSample"]), ("/rosout", ["rcl_interfaces/msg/Log"]),
             ("/twice", ["std_msgs/msg/String", "std_msgs/msg/Int32"])]
    change = bridge.graph_change({}, graph)
    assert change.add == (("/rosout", "rcl_interfaces/msg/Log"), ("/spindle/sample", "planer_msgs/msg/SpindleSample"))
    assert change.remove == ()
    only = bridge.graph_change({}, graph, frozenset({"/spindle/sample"}))
    assert only.add == (("/spindle/sample", "planer_msgs/msg/SpindleSample"),)
    advertised = dict(change.add)
    assert bridge.graph_change(advertised, graph) == bridge.GraphChange((), ())
    retyped = [("/spindle/sample", ["std_msgs/msg/String"])]
    change = bridge.graph_change(advertised, retyped)
    assert change.remove == ("/rosout", "/spindle/sample")
    assert change.add == (("/spindle/sample", "std_msgs/msg/String"),)


def test_a_channel_is_watched_from_its_first_client_to_its_last():
    w = bridge.Watchers()
    assert w.subscribe(1, 10) and not w.subscribe(1, 11) and not w.subscribe(1, 10)
    assert not w.unsubscribe(1, 10) and w.watched(1)
    assert w.unsubscribe(1, 11) and not w.watched(1)
    assert not w.unsubscribe(1, 11)                      # a second unsubscribe (channel closed) is no event
    assert w.subscribe(2, 10)
    w.forget(2)
    assert not w.watched(2) and w.subscribe(2, 10)


def test_topic_names():
    assert bridge.topic_name_problem("/spindle/sample") is None
    for bad in ("spindle/sample", "/spindle/", "/1x", "/a b", ""):
        assert bridge.topic_name_problem(bad)
