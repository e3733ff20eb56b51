"""planer-echo TOPIC [--once] [--count N]: print messages on a topic in the shape of `ros2 topic echo`."""
import sys

import rclpy

from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem, quiet_on_closed_pipe
from planer_tools.graph import tool_node, live_topic_names, qos_matching_publishers, wait_for_topic_type
from planer_tools.msg_format import DEFAULT_TRUNCATE, format_message, import_type

PROG = "planer-echo"


def _parser():
    p = OneLineArgumentParser(prog=PROG, description="Print messages on a ROS 2 topic (like ros2 topic echo).")
    p.add_argument("topic", help="topic name, e.g. /spindle/sample")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--count", type=int, default=0, help="exit after N messages (default: run until Ctrl-C)")
    p.add_argument("--wait-s", type=float, default=5.0, help="how long to wait for the topic to appear (s)")
    p.add_argument("--truncate", type=int, default=DEFAULT_TRUNCATE,
                   help="show at most N array elements (0 = all), as ros2 topic echo --truncate-length")
    return p


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    args = _parser().parse_args(argv)
    if args.count < 0:
        return fail(PROG, f"--count must be >= 0, got {args.count}")
    if problem := finite_seconds_problem("--wait-s", args.wait_s, 3600.0):
        return fail(PROG, problem)
    if args.once and args.count:
        return fail(PROG, "--once and --count exclude each other")
    topic = args.topic if args.topic.startswith("/") else "/" + args.topic
    limit = 1 if args.once else args.count

    with tool_node("planer_echo") as (node, executor):
        type_name = wait_for_topic_type(node, topic, args.wait_s, lambda t: executor.spin_once(timeout_sec=t))
        if type_name is None:
            live = ", ".join(live_topic_names(node)) or "none"
            return fail(PROG, f"unknown topic '{topic}': nothing seen within {args.wait_s:g} s (live topics: {live})")
        try:
            msg_type = import_type(type_name)
        except ValueError as exc:
            return fail(PROG, f"topic '{topic}': {exc}")
        received = 0

        def on_message(msg):
            nonlocal received
            received += 1
            print(format_message(msg, args.truncate))
            print("---", flush=True)

        # a deep reader queue: printing is slower than a 1 kHz stream, and --count N should show N
        # consecutive messages rather than whatever survived a keep-last-10 queue
        node.create_subscription(msg_type, topic, on_message, qos_matching_publishers(node, topic, depth=1000))
        while rclpy.ok() and (limit == 0 or received < limit):
            executor.spin_once(timeout_sec=0.1)
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
