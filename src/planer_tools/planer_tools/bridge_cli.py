"""planer-bridge: the live ROS topics over the Foxglove WebSocket protocol (Foxglove, PlotJuggler).

Every topic of the graph (polled each second) is a channel: message encoding ``cdr``, schema the
``ros2msg`` definition with its dependencies. A topic is subscribed on ROS only while a client watches
its channel, raw: the CDR bytes go out as received, stamped with their receive time, never decoded.
Binds to 127.0.0.1 unless ``--host`` says otherwise. SIGINT/SIGTERM stop the server, exit 0.
"""
import queue
import signal
import sys
import time

import foxglove
import rclpy
from foxglove import Channel, Schema
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rosbags.typesys import TypesysError

from planer_tools import msg_types
from planer_tools.bridge import (DEFAULT_HOST, DEFAULT_PORT, GRAPH_POLL_S, MESSAGE_ENCODING, Watchers,
                                 graph_change, topic_name_problem)
from planer_tools.cli import OneLineArgumentParser, fail
from planer_tools.graph import qos_matching_publishers
from planer_tools.msg_format import import_type

PROG = "planer-bridge"
READER_DEPTH = 1000   # a second of a 1 kHz stream queued while the bridge is busy


def _parser():
    p = OneLineArgumentParser(prog=PROG, description="Serve the live ROS topics over the Foxglove WebSocket "
                                                     "protocol (subprotocol foxglove.sdk.v1).")
    p.add_argument("--host", default=DEFAULT_HOST,
                   help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 opens it to the "
                        "network)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (default 8765; 0: any free one)")
    p.add_argument("--topics", nargs="+", metavar="T", help="bridge only these topics (default: every topic)")
    return p


class _Listener:
    """foxglove ServerListener: called on the server's thread, so it only queues the event for the
    spin loop's thread, which owns every ROS entity (EventsExecutor has no guard conditions to wake it)."""

    def __init__(self):
        self.events = queue.SimpleQueue()

    def _put(self, subscribed, client, channel):
        self.events.put((subscribed, channel.id, client.id))

    def on_subscribe(self, client, channel):
        self._put(True, client, channel)

    def on_unsubscribe(self, client, channel):
        self._put(False, client, channel)


class Bridge:
    """Channels following the graph; a raw ROS subscription per watched channel."""

    def __init__(self, node, context, listener, wanted=None):
        self.node, self.context, self.listener, self.wanted = node, context, listener, wanted
        self.types = {}          # topic -> type, for open channels and for skipped topics
        self.channels = {}       # topic -> foxglove Channel
        self.classes = {}        # topic -> generated message class (the type support)
        self.topic_of = {}       # channel id -> topic
        self.subscriptions = {}  # topic -> rclpy Subscription, while watched
        self.watchers = Watchers()
        node.create_timer(GRAPH_POLL_S, self.poll_graph)
        self.poll_graph()

    def poll_graph(self):
        change = graph_change(self.types, self.node.get_topic_names_and_types(), self.wanted)
        for topic in change.remove:
            self._close(topic)
        for topic, type_name in change.add:
            self._advertise(topic, type_name)

    def _advertise(self, topic, type_name):
        self.types[topic] = type_name
        try:
            msg_class = import_type(type_name)
            text, encoding = msg_types.msgdef(type_name)
        except (ValueError, TypesysError) as exc:
            self.node.get_logger().warning(f"{topic} not bridged: {exc}")
            return
        schema = Schema(name=type_name, encoding=encoding, data=text.encode())
        channel = Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING, context=self.context)
        self.channels[topic], self.classes[topic], self.topic_of[channel.id()] = channel, msg_class, topic

    def _close(self, topic):
        self.types.pop(topic)
        channel = self.channels.pop(topic, None)
        if channel is None:
            return
        self._unsubscribe(topic)
        self.classes.pop(topic)
        self.topic_of.pop(channel.id())
        self.watchers.forget(channel.id())
        channel.close()

    def handle_events(self):
        while True:
            try:
                subscribed, channel_id, client_id = self.listener.events.get_nowait()
            except queue.Empty:
                return
            topic = self.topic_of.get(channel_id)
            if topic is None:
                continue   # a channel closed meanwhile
            if subscribed and self.watchers.subscribe(channel_id, client_id):
                self._subscribe(topic)
            elif not subscribed and self.watchers.unsubscribe(channel_id, client_id):
                self._unsubscribe(topic)

    def _subscribe(self, topic):
        channel = self.channels[topic]

        def forward(cdr: bytes) -> None:
            # stamped on taking it: EventsExecutor gives no message info (the middleware's receive time)
            channel.log(cdr, log_time=time.time_ns())

        qos = qos_matching_publishers(self.node, topic, depth=READER_DEPTH)
        self.subscriptions[topic] = self.node.create_subscription(self.classes[topic], topic, forward, qos,
                                                                  raw=True)

    def _unsubscribe(self, topic):
        subscription = self.subscriptions.pop(topic, None)
        if subscription is not None:
            self.node.destroy_subscription(subscription)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    wanted = None
    if args.topics:
        problem = next(filter(None, map(topic_name_problem, args.topics)), None)
        if problem:
            return fail(PROG, problem)
        wanted = frozenset(args.topics)
    if not 0 <= args.port <= 65535:
        return fail(PROG, f"--port {args.port}: expected 0..65535")
    stop = []
    rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    node = rclpy.create_node("planer_bridge", start_parameter_services=False)
    executor = EventsExecutor()
    server = None
    try:
        listener, context = _Listener(), foxglove.Context()
        try:
            server = foxglove.start_server(name=PROG, host=args.host, port=args.port, server_listener=listener,
                                           context=context)
        except RuntimeError as exc:
            reason = str(exc).split("Failed to bind port: ")[-1]
            return fail(PROG, f"cannot listen on {args.host}:{args.port}: {reason}")
        bridge = Bridge(node, context, listener, wanted)
        executor.add_node(node)
        print(f"{PROG}: serving on ws://{args.host}:{server.port} (subprotocol foxglove.sdk.v1)", flush=True)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.05)
            bridge.handle_events()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if server is not None:
            server.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
