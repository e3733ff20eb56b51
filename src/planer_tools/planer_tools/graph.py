"""Small helpers over the ROS graph: wait for a topic's type, and a QoS that matches its publishers."""
import contextlib
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


def wait_for_topic_type(node, topic: str, timeout_s: float, spin_once):
    """Return the type string of `topic` once a publisher or subscriber is seen, or None at the timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        for name, types in node.get_topic_names_and_types():
            if name == topic and types:
                return types[0]
        if time.monotonic() >= deadline:
            return None
        spin_once(0.05)


def fully_qualified(namespace: str, name: str) -> str:
    """``/ns/name`` from a graph entry's node namespace and node name."""
    return f"{namespace.rstrip('/')}/{name}"


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"   # the graph's name for an endpoint whose node is not discovered yet


def publishers_on(node, topic: str) -> tuple[set, int]:
    """(fully qualified names of the nodes publishing on ``topic`` now, how many publishers have no
    known node yet: discovery tells endpoints before the node that owns them, most visibly across hosts)."""
    infos = node.get_publishers_info_by_topic(topic)
    names = {fully_qualified(i.node_namespace, i.node_name) for i in infos if i.node_name != UNKNOWN_NODE}
    return names, sum(i.node_name == UNKNOWN_NODE for i in infos)


def publisher_names(node, topic: str) -> set:
    """Fully qualified names of the nodes publishing on ``topic`` now (see :func:`publishers_on`)."""
    return publishers_on(node, topic)[0]


def qos_matching_publishers(node, topic: str, depth: int = 10) -> QoSProfile:
    """Reliable unless any publisher is best-effort; transient-local only if every publisher offers it."""
    infos = node.get_publishers_info_by_topic(topic)
    qos = QoSProfile(depth=depth)
    if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


def live_topic_names(node):
    return sorted(name for name, _ in node.get_topic_names_and_types())


@contextlib.contextmanager
def tool_node(name: str):
    """rclpy initialised, one node on a SingleThreadedExecutor; always shut down. Ctrl-C ends quietly."""
    rclpy.init(args=None)
    node = rclpy.create_node(name, start_parameter_services=False)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        yield node, executor
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


class FirstSourceFilter:
    """The ROS side of ``planer_tools.first_source`` for one subscription: each sample is taken or refused
    by its stream; a refusal looks up the topic's publishers (at most once a second) and logs them at ERROR
    when they change; ``problem`` is the text for the node's /diagnostics ('' = none)."""

    COUNT_EVERY_S = 0.01         # how often the publisher count is looked up (only for a sample that does
                                 # not continue the stream taken; cached in between)
    REPORT_EVERY_S = 1.0

    def __init__(self, node, topic: str, on_problem=None):
        from .first_source import FirstSource     # noqa: PLC0415 (kept next to its only user)
        self.node, self.topic, self.on_problem = node, topic, on_problem
        self.source = FirstSource(topic)
        self._count, self._counted_s, self._reported_s = 0, -1.0, -1.0

    def accept(self, msg, info=None) -> bool:
        now = time.monotonic()
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        if self.source.continues(msg.sample_index, seq):
            return self.source.take(msg.sample_index, seq, now, 1)
        if now - self._counted_s > self.COUNT_EVERY_S:
            self._count, self._counted_s = self.node.count_publishers(self.topic), now
        if self.source.take(msg.sample_index, seq, now, self._count):
            return True
        if now - self._reported_s > self.REPORT_EVERY_S:
            self._reported_s = now
            infos = self.node.get_publishers_info_by_topic(self.topic)
            names = tuple(sorted(f"{fully_qualified(i.node_namespace, i.node_name)} "
                                 f"[gid {bytes(i.endpoint_gid[:8]).hex()}]" for i in infos))
            if names != self.source.publishers:
                self.source.publishers = names
                self.node.get_logger().error(self.source.problem)
                if self.on_problem is not None:
                    self.on_problem()
        return False

    @property
    def problem(self) -> str:
        return self.source.problem


def first_source_subscription(node, msg_type, topic: str, callback, qos, on_problem=None):
    """A subscription whose ``callback(msg)`` gets only the samples of the stream taken first
    (``FirstSourceFilter``); returns (subscription, filter).  Messages taken from the subscription's handle
    (``take_message``: message and info) go through ``filter.accept(msg, info)``, which also uses the
    publisher's sequence number."""
    f = FirstSourceFilter(node, node.resolve_topic_name(topic), on_problem)    # reports name the whole name

    def take(msg):        # no message-info argument: rclpy 7.1's EventsExecutor raises SystemError on one
        if f.accept(msg):
            callback(msg)
    return node.create_subscription(msg_type, topic, take, qos), f
