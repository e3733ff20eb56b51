"""planer-diagnostics [--once] [--timeout S]: every node's latest status on /diagnostics, one line each.

Each line: the status name ("<node>: <task>"), the level word (OK, WARN, ERROR, STALE) and the message.
--once: listen one full 1 Hz round after the first status (at most --timeout, default 3 s), print the table
and exit 0; nothing heard: one line on stderr, exit 1.  Without --once: print the table every second until
Ctrl-C (or --timeout); a status not renewed for --stale-s shows as STALE.  Bad arguments: one line, exit 2.
"""
import sys
import time

import rclpy
from rclpy.qos import QoSProfile

from planer_tools import contract
from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem, quiet_on_closed_pipe
from planer_tools.diagnostics import remember, table_lines
from planer_tools.graph import publisher_names, tool_node
from planer_tools.msg_format import import_type

PROG = "planer-diagnostics"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
ONCE_TIMEOUT_S = 3.0
ROUND_S = 1.2            # one report period of a 1 Hz publisher, and some
REFRESH_S = 1.0


def _parser():
    p = OneLineArgumentParser(prog=PROG, description="Latest status of every node on /diagnostics, one line each: "
                                                     "name, level (OK/WARN/ERROR/STALE), message.")
    p.add_argument("--once", action="store_true", help="print the table once and exit")
    p.add_argument("--timeout", type=float, default=None,
                   help=f"--once: wait at most S seconds for statuses (default {ONCE_TIMEOUT_S:g}); "
                        "otherwise: stop after S seconds (default: run until Ctrl-C)")
    p.add_argument("--stale-s", type=float, default=3.0,
                   help="watching: a status not renewed for this long shows as STALE (default 3)")
    return p


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    args = _parser().parse_args(argv)
    if args.timeout is not None and (problem := finite_seconds_problem("--timeout", args.timeout, 86400.0)):
        return fail(PROG, problem)
    if problem := finite_seconds_problem("--stale-s", args.stale_s, 86400.0):
        return fail(PROG, problem)
    try:
        msg_type = import_type(DIAGNOSTIC_ARRAY)
    except ValueError as exc:
        return fail(PROG, str(exc))
    latest = {}

    def on_array(msg):
        now = time.monotonic()
        for s in msg.status:
            remember(latest, s.name, s.level, s.message, s.hardware_id, now)

    with tool_node("planer_diagnostics") as (node, executor):
        node.create_subscription(msg_type, contract.DIAGNOSTICS, on_array, QoSProfile(depth=100))
        start = time.monotonic()
        if args.once:
            deadline = start + (ONCE_TIMEOUT_S if args.timeout is None else args.timeout)
            first = None
            while rclpy.ok() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                if latest and first is None:
                    first = time.monotonic()
                if first is not None and time.monotonic() - first >= ROUND_S:
                    break
            if not latest:
                pubs = ", ".join(sorted(publisher_names(node, contract.DIAGNOSTICS))) or "none"
                print(f"{PROG}: no status on {contract.DIAGNOSTICS} within {deadline - start:g} s "
                      f"(publishers: {pubs})", file=sys.stderr)
                return 1
            print("\n".join(table_lines(latest)), flush=True)
            return 0
        end = None if args.timeout is None else start + args.timeout
        next_print = start + REFRESH_S
        while rclpy.ok() and (end is None or time.monotonic() < end):
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if now >= next_print:
                next_print = now + REFRESH_S
                lines = table_lines(latest, now, args.stale_s) or [f"(no status on {contract.DIAGNOSTICS} yet)"]
                print(f"--- {time.strftime('%H:%M:%S')}\n" + "\n".join(lines), flush=True)
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
