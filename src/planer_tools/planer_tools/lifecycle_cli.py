"""planer-lifecycle NODE get|configure|activate|deactivate|cleanup: a managed node's state, as ``ros2 lifecycle``.

Calls the node's lifecycle services (``/<node>/get_state``, ``/<node>/change_state``) and prints the state after
(``unconfigured``, ``inactive``, ``active``, ``finalized``).  Bad arguments, or a node that does not answer: one line
on stderr and exit 2.  A refused transition: exit 1 with the reason, which is the state machine's (the transition
is not available from the current state: the ones that are are named) or the node's own (its error log line, read
from ``/rosout`` during the call).
"""
import sys

from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem
from planer_tools.graph import tool_node
from planer_tools.service_tools import spin_until

VERBS = ("get", "configure", "activate", "deactivate", "cleanup")


def _wait(executor, done, timeout_s: float) -> bool:
    return spin_until(executor, done, timeout_s, step_s=0.05)


def _call(node, executor, srv_type, service: str, request, timeout_s: float):
    """The answer, or None when the service is not there or does not answer within the timeout."""
    client = node.create_client(srv_type, service)
    if not _wait(executor, client.service_is_ready, timeout_s):
        return None
    future = client.call_async(request)
    if not _wait(executor, future.done, timeout_s):
        return None
    return future.result()


def main(argv=None) -> int:
    prog = "planer-lifecycle"
    p = OneLineArgumentParser(prog=prog, description="Get or change a managed node's lifecycle state "
                                                     "(like ros2 lifecycle get/set).")
    p.add_argument("node", help="node name, e.g. lqg_controller")
    p.add_argument("verb", choices=VERBS, help="get: print the state; the others: that transition, then the state")
    p.add_argument("--timeout-s", type=float, default=10.0, help="wait this long for each service (default 10)")
    args = p.parse_args(argv)
    if problem := finite_seconds_problem("--timeout-s", args.timeout_s):
        return fail(prog, problem)
    node_name = args.node.strip("/")
    if not node_name or any(not (c.isalnum() or c in "_/") for c in node_name):
        return fail(prog, f"node {args.node!r}: expected a node name such as lqg_controller")
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
    from rcl_interfaces.msg import Log
    with tool_node("planer_lifecycle") as (node, executor):
        base = f"/{node_name}"
        state = _call(node, executor, GetState, f"{base}/get_state", GetState.Request(), args.timeout_s)
        if state is None:
            return fail(prog, f"node '{node_name}' has no lifecycle service {base}/get_state within "
                              f"{args.timeout_s:g} s (is it running, and a managed node?)")
        before = state.current_state.label
        if args.verb == "get":
            print(before)
            return 0
        errors = []
        short = node_name.rsplit("/", 1)[-1]
        node.create_subscription(Log, "/rosout", lambda m: errors.append(m.msg)
                                 if m.level >= Log.ERROR and m.name.rsplit(".", 1)[-1] == short else None, 100)
        # the node's log publisher found first, so that a refusal's reason is not missed
        _wait(executor, lambda: any(i.node_name == short for i in node.get_publishers_info_by_topic("/rosout")),
              min(args.timeout_s, 3.0))
        available = _call(node, executor, GetAvailableTransitions, f"{base}/get_available_transitions",
                          GetAvailableTransitions.Request(), args.timeout_s)
        names = sorted({t.transition.label for t in available.available_transitions}) if available else []
        transition = Transition(label=args.verb)
        result = _call(node, executor, ChangeState, f"{base}/change_state",
                       ChangeState.Request(transition=transition), args.timeout_s)
        if result is None:
            return fail(prog, f"node '{node_name}' did not answer {base}/change_state within {args.timeout_s:g} s")
        if not result.success and args.verb in names:
            _wait(executor, lambda: bool(errors), 2.0)       # the node's own reason, if it logged one
        after = _call(node, executor, GetState, f"{base}/get_state", GetState.Request(), args.timeout_s)
        after_label = after.current_state.label if after is not None else "unknown (no answer)"
        if result.success:
            print(after_label)
            return 0
        if names and args.verb not in names:
            reason = f"{args.verb} is not a transition from {before} (from {before}: {', '.join(names)})"
        else:
            reason = errors[-1].removeprefix(f"{args.verb} refused: ") if errors else \
                f"its {args.verb} callback failed (no reason on /rosout)"
        print(after_label)
        print(f"{prog}: {node_name} refused {args.verb}: {reason}", file=sys.stderr)
        return 1
    return 1


if __name__ == "__main__":
    sys.exit(main())
