"""planer-record OUT_DIR (--all | --topics T ...) [--duration S] [--count N]: record topics into a rosbag2 bag.

The bag is what ``ros2 bag record -s mcap`` writes on Jazzy (:mod:`planer_tools.bag`): one MCAP file and
``metadata.yaml``, definitions embedded, each topic with the QoS its publishers offer.  Subscriptions are
raw (the CDR bytes as they arrived), with a QoS compatible with every publisher (reliable if all are,
transient-local if all are) and a reader queue of ``--queue-depth`` (5000: five seconds of a 1 kHz stream
while the recorder is held up); each message is stamped with its wall-clock receive time in ns.
``--all`` takes every topic with a publisher at the start and looks for new ones every second (every
0.1 s in the first two, while discovery is under way).
It stops on SIGINT/SIGTERM, after ``--duration`` seconds or once ``--count`` messages of ``--count-topic``
are written; the bag is closed either way and one summary line is printed: messages per topic and the
gaps in ``/spindle/sample``'s ``sample_index`` (read from the bytes, no deserialisation).
"""
import importlib
import signal
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.rosbag2 import WriterError

from planer_tools import bag, msg_types
from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem

PROG = "planer-record"
GRAPH_POLL_S = 1.0
STARTUP_POLL_S, STARTUP_S = 0.1, 2.0   # discovery is under way at the start: look more often then
DEFAULT_QUEUE_DEPTH = 5000


def _parser():
    p = OneLineArgumentParser(prog=PROG, description="Record topics into a rosbag2 bag (MCAP storage).")
    p.add_argument("out_dir", metavar="OUT_DIR", help="bag folder to create (new, or an empty folder)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--all", action="store_true", help="every topic with a publisher, also ones appearing later")
    which.add_argument("--topics", nargs="+", metavar="T", help="only these topics")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--count", type=int, metavar="N", help="stop once N messages of --count-topic are written")
    p.add_argument("--count-topic", default=bag.INDEXED_TOPIC, metavar="T",
                   help=f"the topic --count counts (default {bag.INDEXED_TOPIC})")
    p.add_argument("--queue-depth", type=int, default=DEFAULT_QUEUE_DEPTH, metavar="N",
                   help=f"reader queue per topic, holds a stall (default {DEFAULT_QUEUE_DEPTH})")
    p.add_argument("--wait-s", type=float, default=5.0, metavar="S",
                   help="with --topics: how long each topic may take to appear (default 5)")
    p.add_argument("--quiet", action="store_true", help="no line per subscribed topic, only the summary")
    return p


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def offered_qos(info) -> "bag.Qos":
    q = info.qos_profile
    return bag.qos_from_policies(q.history, q.depth, q.reliability, q.durability, q.deadline.nanoseconds,
                                 q.lifespan.nanoseconds, q.liveliness, q.liveliness_lease_duration.nanoseconds,
                                 q.avoid_ros_namespace_conventions)


def _message_class(msgtype: str):
    pkg, _, name = msg_types.normalized(msgtype).split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class BagRecorder:
    """Subscribes ``node`` to the topics and writes what arrives into the bag at ``out_dir``.

    ``topics`` None records every topic with a publisher (call :meth:`poll_graph` to pick up new ones).
    Usable in-process (a benchmark): spin ``node`` in any executor, then :meth:`close`.
    """

    def __init__(self, node, out_dir: str, topics=None, queue_depth: int = DEFAULT_QUEUE_DEPTH, log=None):
        self.node, self.topics, self.queue_depth = node, topics, queue_depth
        self.log = log or (lambda line: None)
        self.bag = bag.BagWriter(out_dir)
        self.summary = self.bag.summary
        self._subscriptions = []
        self._closed = False

    def poll_graph(self) -> list:
        """Subscribe to every wanted topic that has publishers and is not recorded yet; the new topics."""
        added = []
        for topic, types in self.node.get_topic_names_and_types():
            if (self.topics is not None and topic not in self.topics) or self.bag.has(topic) \
                    or topic in self.summary.skipped or not types:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            if why := self._not_recordable(types):
                self.summary.skipped[topic] = why
                self.log(f"{PROG}: not recording {topic}: {why}")
                continue
            self._subscribe(topic, types[0], infos)
            added.append(topic)
        return added

    @staticmethod
    def _not_recordable(types) -> str | None:
        if not types:
            return "no type in the graph"
        if len(types) > 1:
            return f"more than one type ({', '.join(types)})"
        if not msg_types.known(types[0]):
            return f"type {types[0]} has no definition here"
        try:
            _message_class(types[0])
        except (ImportError, AttributeError):
            return f"type {types[0]} does not import"
        return None

    def _subscribe(self, topic: str, msgtype: str, infos) -> None:
        offered = [offered_qos(i) for i in infos]
        sq = bag.subscription_qos(offered, msgtype, self.queue_depth)
        self.bag.add_topic(topic, msgtype, offered, str(infos[0].topic_type_hash))
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=sq.depth,
                         reliability=ReliabilityPolicy.RELIABLE if sq.reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if sq.transient_local
                         else DurabilityPolicy.VOLATILE)
        write = self.bag.write

        def on_message(data, topic=topic):
            if not self._closed:
                write(topic, data, time.time_ns())

        self._subscriptions.append(self.node.create_subscription(_message_class(msgtype), topic, on_message, qos,
                                                                 raw=True))
        self.log(f"{PROG}: recording {topic} ({msg_types.normalized(msgtype)}, "
                 f"{'reliable' if sq.reliable else 'best effort'}, "
                 f"{'transient local' if sq.transient_local else 'volatile'}, depth {sq.depth})")

    def close(self) -> "bag.Summary":
        """Stop writing, drop the subscriptions, finish the bag (MCAP summary, metadata.yaml)."""
        if not self._closed:
            self._closed = True
            for sub in self._subscriptions:
                self.node.destroy_subscription(sub)
            self.bag.close()
        return self.summary


def _resolve_topics(node, executor, topics, wait_s: float):
    """Each named topic once it has a publisher; (None, problem) for one that does not appear in time."""
    deadline = time.monotonic() + wait_s
    while True:
        live = {t for t, _ in node.get_topic_names_and_types() if node.get_publishers_info_by_topic(t)}
        missing = [t for t in topics if t not in live]
        if not missing:
            return topics, None
        if time.monotonic() >= deadline:
            return None, f"topic {missing[0]}: no publisher within {wait_s:g} s (--wait-s)"
        executor.spin_once(timeout_sec=0.05)


def record(node, executor, out_dir: str, topics=None, duration_s=None, count=None, count_topic=bag.INDEXED_TOPIC,
           queue_depth: int = DEFAULT_QUEUE_DEPTH, should_stop=lambda: False, log=None) -> "bag.Summary":
    """Record until ``should_stop()``, ``duration_s`` or ``count`` messages on ``count_topic``; the summary.
    ``node`` must be in ``executor`` (spun here, one callback at a time)."""
    recorder = BagRecorder(node, out_dir, topics, queue_depth, log)
    try:
        start = time.monotonic()
        next_poll = start
        counts = recorder.summary.counts
        while not should_stop():
            now = time.monotonic()
            if duration_s is not None and now - start >= duration_s:
                break
            if count is not None and counts.get(count_topic, 0) >= count:
                break
            if now >= next_poll and (topics is None or len(counts) + len(recorder.summary.skipped) < len(topics)):
                recorder.poll_graph()
                next_poll = now + (STARTUP_POLL_S if now - start < STARTUP_S else GRAPH_POLL_S)
            executor.spin_once(timeout_sec=0.05)
    finally:
        summary = recorder.close()
    return summary


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.duration is not None and (problem := finite_seconds_problem("--duration", args.duration)):
        return fail(PROG, problem)
    if args.count is not None and args.count < 1:
        return fail(PROG, f"--count {args.count}: expected >= 1 message")
    if args.queue_depth < 1:
        return fail(PROG, f"--queue-depth {args.queue_depth}: expected >= 1")
    if problem := finite_seconds_problem("--wait-s", args.wait_s, 3600.0):
        return fail(PROG, problem)
    if problem := bag.out_dir_problem(args.out_dir):
        return fail(PROG, problem)
    topics = None if args.all else list(dict.fromkeys(_absolute(t) for t in args.topics))
    count_topic = _absolute(args.count_topic)
    if args.count is not None and topics is not None and count_topic not in topics:
        return fail(PROG, f"--count-topic {count_topic}: not among --topics")
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))

    stop = []
    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = rclpy.create_node("planer_record", start_parameter_services=False)
    executor = EventsExecutor()          # 80 us per message here, the SingleThreadedExecutor 200 us
    executor.add_node(node)
    try:
        if topics is not None:
            topics, problem = _resolve_topics(node, executor, topics, args.wait_s)
            if problem:
                return fail(PROG, problem)
            types = dict(node.get_topic_names_and_types())
            for topic in topics:
                if why := BagRecorder._not_recordable(types.get(topic, [])):
                    return fail(PROG, f"topic {topic}: {why}")
        try:
            summary = record(node, executor, args.out_dir, topics, args.duration, args.count, count_topic,
                             args.queue_depth, should_stop=lambda: bool(stop), log=log)
        except (OSError, WriterError) as exc:      # a full disk, the folder taken meanwhile
            print(f"{PROG}: {args.out_dir}: cannot write the bag: {exc}", file=sys.stderr)
            return 1
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    print(summary.line(PROG), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
