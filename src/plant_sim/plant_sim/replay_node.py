"""replay: a driver that plays a recorded sensor log or rosbag2 bag through the spindle_plant topics.

``log_path`` is a CSV log (plant_sim/replay.py) or a bag (a rosbag2 directory, or its .mcap file;
plant_sim/bag_replay.py), told apart by what the path is.  A CSV log is published as SpindleSample with the
same QoS, frames and units as spindle_plant (README "Driver boundary"), paced by the log's own time stamps
divided by ``rate_factor``.  A bag's messages are published as the recorded bytes, on ``topics`` (default: the
driver topics /spindle/sample and /feed/sample that the bag has; ``all`` or a list: any recorded topics, for
offline analysis), each with its recorded offered reliability and durability (history and depth, and whatever
the bag does not say, from the contract), paced by the samples' stamps (else the bag's log time) divided by
``rate_factor``.  Commands that answer the samples are counted but cannot act on a recording.  With ``loop`` the
recording plays again and again: a CSV log as one continuing stream (sample_index, stamp and revolution keep
increasing across the seam, as the contract wants, while probe readings, encoder count and index state start
over from the log's first sample: a jump in angle unless the log holds whole revolutions; before the log's
index the angle is again unknown); a bag as recorded, byte for byte (its sample_index starts over each pass).

Diagnostics: "replay: playback" on /diagnostics at 1 Hz (hardware_id "replay-log"): samples published per
second over the window (a bag's /spindle/sample messages, or all its messages without) against the recording's
rate times ``rate_factor`` (WARN beyond ``diagnostics.RATE_TOLERANCE`` while playing), the position in the
recording, loops and commands seen.
"""
import importlib
import math
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.node_main import run_node
from planer_tools.msg_types import typestore
from planer_tools.ros_params import declare
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV, TWO_PI

from .bag_replay import ALL, is_bag, read_bag
from .replay import read_log
from .ground_truth import stamp as _stamp

MATCH_SETTLE_S = 0.3
DRIVER_TOPICS = (contract.absolute(contract.SPINDLE_SAMPLE), contract.absolute(contract.FEED_SAMPLE))  # bag names
# The topic map's profiles: what a bag's topic falls back to where its recording does not say.
CONTRACT_QOS = {contract.absolute(name): qos for name, qos in {
    contract.SPINDLE_SAMPLE: contract.CONTROL_STREAM, contract.ACTUATOR_COMMAND: contract.CONTROL_STREAM,
    contract.FEED_SAMPLE: contract.CONTROL_STREAM, contract.GROUND_TRUTH_PROFILE: contract.GROUND_TRUTH_STREAM,
    contract.GROUND_TRUTH_QUALITY: contract.RESULTS, contract.RUNOUT_REFERENCE: contract.LATCHED,
    contract.CONTROLLER_STATUS: contract.RESULTS, contract.PHOTOMETRIC_FRAME: contract.SENSOR_FRAMES,
    contract.MEASURED_PROFILE: contract.RESULTS, contract.SURFACE_QUALITY: contract.RESULTS,
    contract.DEFECT_DIAGNOSIS: contract.RESULTS, contract.CAMERA_IMAGE: contract.SENSOR_FRAMES,
    contract.CAMERA_INFO: contract.SENSOR_FRAMES, contract.CLOCK: contract.CLOCK_STREAM,
}.items()}   # as bags name the topics
DEFAULT_QOS = QoSProfile(depth=10)     # /diagnostics, any other topic: reliable, keep last 10, volatile


def bag_qos(topic: str, offered) -> QoSProfile:
    """The recorded offer (bag_replay.TopicQos) where it says, else the contract's profile for the topic."""
    base = CONTRACT_QOS.get(topic, DEFAULT_QOS)
    history = base.history if offered.keep_all is None else (
        HistoryPolicy.KEEP_ALL if offered.keep_all else HistoryPolicy.KEEP_LAST)
    reliability = base.reliability if offered.reliable is None else (
        ReliabilityPolicy.RELIABLE if offered.reliable else ReliabilityPolicy.BEST_EFFORT)
    durability = base.durability if offered.transient_local is None else (
        DurabilityPolicy.TRANSIENT_LOCAL if offered.transient_local else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=history, depth=offered.depth or base.depth, reliability=reliability,
                      durability=durability)


def message_class(msgtype: str):
    """The installed Python class of ``pkg/msg/Name``."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def wanted_topics(value):
    """The ``topics`` parameter as read_bag takes it: None (the driver topics), ["all"] or a list of names."""
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not value or not all(isinstance(t, str) and t for t in value):
        raise ValueError(f"parameter topics = {value!r}: expected 'all' or a list of topic names, "
                         "e.g. [/spindle/sample, /feed/sample]")
    if list(value) == list(DRIVER_TOPICS):
        return None
    return [ALL] if ALL in value else list(value)


def sample_stamp_s(data: bytes) -> float:
    """The stamp [s] of a serialized SpindleSample."""
    stamp = deserialize_message(data, SpindleSample).header.stamp
    return stamp.sec + 1e-9 * stamp.nanosec


class ReplayNode(Node):
    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        # Every parameter is read once, here: read-only, so that a set at run time is refused ("read-only")
        # rather than accepted and ignored.
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        path = d("log_path", "", "CSV sensor log (plant_sim/replay.py) or rosbag2 bag (directory or .mcap) to play")
        topics = self.declare_parameter("topics", list(DRIVER_TOPICS), ParameterDescriptor(
            description="bag topics to play: the driver topics the bag has, 'all', or a list", read_only=True,
            dynamic_typing=True)).value
        self.rate_factor = d("rate_factor", 1.0, "playback speed, 1.0 = as recorded, 0.001..1000",
                             float_range=(1e-3, 1e3))
        self.loop = d("loop", False, "start again at the end of the log")
        self.wait_for_subscribers = d("wait_for_subscribers", 0, "start playing once this many subscribers listen",
                                      int_range=(0, 1000))
        if not path:
            raise ValueError("parameter log_path is empty: expected the path of a CSV sensor log or a rosbag2 bag")
        self.bag = None
        if is_bag(path):
            self.bag = read_bag(path, wanted_topics(topics), default_topics=DRIVER_TOPICS,
                                clock_topic=DRIVER_TOPICS[0], stamp_s=sample_stamp_s, typestore=typestore())
            self.samples = self.bag.messages          # .time_s on the bag's clock
            self._bag_pubs = {}
            for topic, info in self.bag.topics.items():
                try:
                    cls = message_class(info.msgtype)
                except (ImportError, AttributeError, ValueError) as exc:
                    raise ValueError(f"{path}: topic {topic} has type {info.msgtype}, which is not installed "
                                     f"here ({exc})") from None
                self._bag_pubs[topic] = self.create_publisher(cls, topic, bag_qos(topic, info.qos))
            first = DRIVER_TOPICS[0] if DRIVER_TOPICS[0] in self._bag_pubs else next(iter(self._bag_pubs))
            self.pub = self._bag_pubs[first]          # the one wait_for_subscribers counts on
            dt = self.bag.period_s
            self._emit = self._emit_bag
        else:
            self.samples = read_log(path)
            if list(topics or ()) != list(DRIVER_TOPICS):
                self.get_logger().warning(f"parameter topics ignored: {path} is a CSV log (topics choose a bag's)")
            self.pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
            dt = self.samples[1].time_s - self.samples[0].time_s if len(self.samples) > 1 else 1e-3
            # one pass in stream time and revolutions, so that a looped stream keeps counting forward
            self._span_s = self.samples[-1].time_s - self.samples[0].time_s + dt
            self._span_revs = self.samples[-1].revolution - self.samples[0].revolution + 1
            self._emit = self._emit_log
        self.next = 0
        self.loops = 0             # completed passes through the recording (loop mode)
        self.commands_seen = 0
        self.finished = False
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self._on_command,
                                 contract.CONTROL_STREAM)
        self._t_log0 = self.samples[0].time_s
        self._t_wall0 = None        # set when playback starts
        self._done_wall = None
        self._ready_since = None    # when the wanted subscribers were first all there
        self._period_s = dt
        self._tick_s = max(dt / self.rate_factor, 1e-4)
        self.create_timer(self._tick_s, self._on_tick)
        self.published = 0
        self._window = (time.monotonic(), 0)          # start of the report window, published then
        self.diagnostics = DiagnosticReporter(self, "playback", "replay-log", self._judge)

    def _judge(self, advance: bool):
        """(level, message, values) over the report window: the playback rate against the log's."""
        now = time.monotonic()
        t0, n0 = self._window
        rate_hz = (self.published - n0) / (now - t0) if now > t0 else math.nan
        expected_hz = self.rate_factor / self._period_s
        playing = self._t_wall0 is not None and self._done_wall is None
        if advance:
            self._window = (now, self.published)
        level = diag.rate_level(rate_hz, expected_hz, judge=playing and now - t0 > 0.5)
        state = "playing" if playing else ("played" if self._done_wall is not None else "waiting for subscribers")
        message = state if level == diag.OK else f"{state}: {diag.rate_problem(rate_hz, expected_hz)}"
        return level, message, {"state": state, "sample_rate_hz": rate_hz, "expected_rate_hz": expected_hz,
                                "rate_checked": playing, "published": self.published,
                                "log_position": self.next, "log_samples": len(self.samples), "loops": self.loops,
                                "commands_seen": self.commands_seen}

    def _emit_log(self, s):
        period = (s.time_s - self.samples[self.next - 1].time_s) if self.next else (
            self._period_s if self.loops else 0.0)
        self.pub.publish(SpindleSample(
            header=Header(stamp=_stamp(s.time_s + self.loops * self._span_s), frame_id=frames.SENSOR),
            sample_index=self.loops * len(self.samples) + self.next, period_s=period, encoder_count=s.encoder_count,
            revolution=s.revolution + (self.loops * self._span_revs if s.index_seen else 0),
            index_seen=s.index_seen,
            angle_rad=TWO_PI * s.encoder_count / ENCODER_COUNTS_PER_REV if s.index_seen else math.nan,
            eddy_a_um=s.eddy_a_um, eddy_b_um=s.eddy_b_um, spindle_speed_rpm=s.spindle_speed_rpm))
        self.published += 1

    def _emit_bag(self, m):
        self._bag_pubs[m.topic].publish(m.data)
        self.published += m.counted

    def _on_command(self, _msg):
        self.commands_seen += 1

    def _phased(self, now: float) -> float:
        """Playback start for a tick at ``now``: half a tick back, so that each recorded instant falls between two
        ticks (a tick a little early or late still publishes it alone) instead of on one."""
        return now - 0.5 * self._tick_s

    def _on_tick(self):
        if self._done_wall is not None:
            # Linger briefly so reliable delivery of the last samples completes before exit.
            self.finished = time.monotonic() - self._done_wall > 0.5
            return
        if self._t_wall0 is None:
            if self.pub.get_subscription_count() < self.wait_for_subscribers:
                self._ready_since = None
                return
            # DDS matches a reader and a writer one side at a time: a writer that publishes the instant it
            # sees the reader can lose the first samples on the reader's side.  Wait a moment for both sides.
            now = time.monotonic()
            if self.wait_for_subscribers and self._ready_since is None:
                self._ready_since = now
            if self.wait_for_subscribers and now - self._ready_since < MATCH_SETTLE_S:
                return
            self._t_wall0 = self._phased(now)
            self._window = (now, self.published)      # the rate is judged from the first sample on
        due = self._t_log0 + (time.monotonic() - self._t_wall0) * self.rate_factor
        while self.next < len(self.samples) and self.samples[self.next].time_s <= due:
            self._emit(self.samples[self.next])
            self.next += 1
        if self.next >= len(self.samples):
            if self.loop:
                self.next, self._t_wall0 = 0, self._phased(time.monotonic())
                self.loops += 1
            else:
                self._done_wall = time.monotonic()


def main(argv=None) -> int:
    return run_node(ReplayNode, argv)


if __name__ == "__main__":
    sys.exit(main())
