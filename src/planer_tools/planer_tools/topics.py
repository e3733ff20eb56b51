"""planer-topics: list live topics with their types, publisher/subscriber counts and measured rates."""
import sys
import time


from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem, quiet_on_closed_pipe
from planer_tools.graph import tool_node, qos_matching_publishers
from planer_tools.msg_format import import_type

PROG = "planer-topics"


def _parser():
    p = OneLineArgumentParser(prog=PROG, description="List live ROS 2 topics with types and measured rates.")
    p.add_argument("--discover-s", type=float, default=1.5, help="time to discover the graph (s)")
    p.add_argument("--measure-s", type=float, default=2.0, help="time to count messages for the rate (s)")
    return p


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    args = _parser().parse_args(argv)
    problem = (finite_seconds_problem("--discover-s", args.discover_s, 3600.0)
               or finite_seconds_problem("--measure-s", args.measure_s, 3600.0))
    if problem:
        return fail(PROG, problem)
    with tool_node("planer_topics") as (node, executor):
        end = time.monotonic() + args.discover_s
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        topics = [(n, t[0]) for n, t in node.get_topic_names_and_types() if t]
        counts = {}
        for name, type_name in topics:
            try:
                msg_type = import_type(type_name)
            except ValueError:
                continue  # a type this machine cannot import: listed without a rate
            counts[name] = 0
            # raw=True: count without deserialising, so big images do not slow the measurement
            node.create_subscription(msg_type, name, lambda _m, n=name: counts.__setitem__(n, counts[n] + 1),
                                     qos_matching_publishers(node, name), raw=True)
        start = time.monotonic()
        while time.monotonic() - start < args.measure_s:
            executor.spin_once(timeout_sec=0.05)
        elapsed = time.monotonic() - start
        width = max([len(n) for n, _ in topics] + [5])
        print(f"{'topic':<{width}}  {'type':<36} {'pubs':>4} {'subs':>4} {'rate_hz':>9}")
        for name, type_name in sorted(topics):
            pubs = len(node.get_publishers_info_by_topic(name))
            subs = max(0, len(node.get_subscriptions_info_by_topic(name)) - (1 if name in counts else 0))
            rate = f"{counts[name] / elapsed:9.1f}" if name in counts else f"{'?':>9}"
            print(f"{name:<{width}}  {type_name:<36} {pubs:>4} {subs:>4} {rate}")
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
