"""Operator commands for the graph's services where the ros2 CLI is missing (its wheels do not exist here).

``planer-identify [--amplitude-v V] [--duration-s S] [--max-hz F] [--timeout-s T] [--namespace NS]``: ask lqg_controller
to identify the spindle and re-tune (the ``Identify`` action; the spindle must be turning and its
samples flowing), the phases on stderr, then the result.  Same as ``ros2 action send_goal /spindle/identify
planer_msgs/action/Identify {} --feedback``; ``--namespace /top`` for a head under ``/top``.

``planer-param get|set NODE NAME [VALUE]``: read or change a node's parameter through its parameter
services, as ``ros2 param get|set``; a refusal prints the node's reason and exits 2.
"""
import sys

from planer_tools import contract
from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem
from planer_tools.graph import tool_node


def spin_until(executor, done, timeout_s: float, step_s: float = 0.1) -> bool:
    """Spin ``executor`` until ``done()`` or ``timeout_s`` of spinning; ``done()`` at the end."""
    waited = 0.0
    while not done() and waited < timeout_s:
        executor.spin_once(timeout_sec=step_s)
        waited += step_s
    return done()



def identify_main(argv=None) -> int:
    prog = "planer-identify"
    p = OneLineArgumentParser(prog=prog, description="Identify the spindle and re-tune lqg_controller (the Identify "
                              "action; Ctrl-C cancels it: the sweep stops, 0 V held).")
    p.add_argument("--amplitude-v", type=float, default=0.0, help="sweep amplitude [V] (0: the 25 V default)")
    p.add_argument("--duration-s", type=float, default=0.0, help="sweep duration [s] (0: the 6 s default)")
    p.add_argument("--max-hz", type=float, default=0.0, help="sweep end frequency [Hz] (0: the 1 kHz default)")
    p.add_argument("--timeout-s", type=float, default=600.0, help="give up (and cancel) after T seconds (default 600)")
    p.add_argument("--namespace", default="/", help="the head's namespace, e.g. /top (default: /)")
    args = p.parse_args(argv)
    for name in ("amplitude_v", "duration_s", "max_hz"):
        value = getattr(args, name)
        if not value >= 0:
            return fail(prog, f"--{name.replace('_', '-')} {value}: expected >= 0 (0 = default)")
    if problem := finite_seconds_problem("--timeout-s", args.timeout_s):
        return fail(prog, problem)
    if not args.namespace.startswith("/"):
        return fail(prog, f"--namespace {args.namespace!r}: expected an absolute namespace such as /top")
    from rclpy.action import ActionClient
    from planer_msgs.action import Identify
    name = contract.absolute(contract.IDENTIFY_ACTION, args.namespace)
    with tool_node("planer_identify") as (node, executor):
        client = ActionClient(node, Identify, name)
        if not spin_until(executor, client.server_is_ready, 10.0):
            return fail(prog, f"no {name} action server within 10 s (is lqg_controller running?)")
        shown = []

        def feedback(msg):
            f = msg.feedback
            line = f"{prog}: {f.phase_name} {100.0 * f.progress:.0f} % ({f.samples} sweep samples)"
            if not shown or shown[-1] != line:
                shown.append(line)
                print(line, file=sys.stderr, flush=True)
        goal = client.send_goal_async(Identify.Goal(sweep_amplitude_v=args.amplitude_v,
                                                    sweep_duration_s=args.duration_s, sweep_max_hz=args.max_hz),
                                      feedback_callback=feedback)
        if not spin_until(executor, goal.done, 10.0) or not goal.result().accepted:
            return fail(prog, f"the goal was not accepted by {name}")
        result = goal.result().get_result_async()
        try:
            finished = spin_until(executor, result.done, args.timeout_s)
        except KeyboardInterrupt:
            finished = False
        if not finished:
            goal.result().cancel_goal_async()
            spin_until(executor, result.done, 2.0)
            if not result.done():
                return fail(prog, f"no answer within {args.timeout_s:g} s (are spindle samples flowing?)")
        r = result.result().result
        print(f"success: {r.success}\nmessage: {r.message}\nfit_pct: {r.fit_pct:.2f}\n"
              f"model_order: {r.model_order}\ngain_revision: {r.gain_revision}")
        return 0 if r.success else 1
    return 1


def _no_such_parameter(node, executor, node_name: str, name: str, timeout_s: float) -> str:
    """'node X has no parameter Y', with the names it does have when it lists them in time."""
    from rcl_interfaces.srv import ListParameters
    client = node.create_client(ListParameters, f"/{node_name}/list_parameters")
    future = client.call_async(ListParameters.Request()) if spin_until(executor, client.service_is_ready, 1.0) else None
    names = sorted(future.result().result.names) if future and spin_until(executor, future.done, timeout_s) else []
    known = [n for n in names if n not in ("use_sim_time", "start_type_description_service")]
    return f"node '{node_name}' has no parameter '{name}'" + (f" (known: {', '.join(known)})" if known else "")


def _value(text: str):
    """A command-line value typed as ros2 param set types it (YAML-like: bool, int, float, string, lists)."""
    import yaml
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def param_main(argv=None) -> int:
    prog = "planer-param"
    p = OneLineArgumentParser(prog=prog, description="Get or set a node parameter (like ros2 param get/set).")
    p.add_argument("verb", choices=("get", "set"))
    p.add_argument("node", help="node name, e.g. lqg_controller")
    p.add_argument("name", help="parameter name")
    p.add_argument("value", nargs="?", help="new value (set), typed as YAML: 1.5, 3, true, [1, 2]")
    p.add_argument("--timeout-s", type=float, default=10.0)
    args = p.parse_args(argv)
    if (args.verb == "set") != (args.value is not None):
        return fail(prog, "set needs NODE NAME VALUE; get takes NODE NAME only")
    if problem := finite_seconds_problem("--timeout-s", args.timeout_s):
        return fail(prog, problem)
    from rcl_interfaces.srv import GetParameters, SetParameters
    from rclpy.parameter import Parameter, parameter_value_to_python
    node_name = args.node.lstrip("/")
    with tool_node("planer_param") as (node, executor):
        if args.verb == "get":
            client = node.create_client(GetParameters, f"/{node_name}/get_parameters")
            request = GetParameters.Request(names=[args.name])
        else:
            try:
                param = Parameter(args.name, value=_value(args.value))
            except (TypeError, ValueError) as exc:
                return fail(prog, f"value {args.value!r}: {exc}")
            client = node.create_client(SetParameters, f"/{node_name}/set_parameters")
            request = SetParameters.Request(parameters=[param.to_parameter_msg()])
        if not spin_until(executor, client.service_is_ready, args.timeout_s):
            return fail(prog, f"node '{node_name}' has no parameter service within {args.timeout_s:g} s")
        future = client.call_async(request)
        if not spin_until(executor, future.done, args.timeout_s):
            return fail(prog, f"node '{node_name}' did not answer within {args.timeout_s:g} s")
        result = future.result()
        if args.verb == "get":
            value = parameter_value_to_python(result.values[0]) if result.values else None
            if value is None:
                return fail(prog, _no_such_parameter(node, executor, node_name, args.name, args.timeout_s))
            print(value)
            return 0
        outcome = result.results[0]
        if not outcome.successful:
            if "undeclared parameter" in (outcome.reason or ""):   # rclpy's reason names none
                return fail(prog, _no_such_parameter(node, executor, node_name, args.name, args.timeout_s))
            return fail(prog, f"refused: {outcome.reason or 'no reason given'}")
        print(f"set {args.name} = {args.value}")
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(identify_main())
