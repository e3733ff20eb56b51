"""One `main` for every node executable: init, build the node, spin, shut down cleanly.

Bad parameters (a ValueError from the node's constructor) are one line on stderr and exit 2,
never a traceback.  ``--help`` lists the node's parameters (name, default, description) and exits 0.
Parameters given to the node that it does not declare are named in a warning (a typo would otherwise be
silently ignored by rclpy), except those that only a shared block of a parameter file gives (a node pattern
ending in a wildcard, ``/**``: facts several nodes read, which this one may not need).  Start-up objects
are frozen out of the garbage collector before spinning.  SIGINT/SIGTERM end the node quietly with exit 0:
the signal only asks the spin loop to stop (within its 0.1 s wait, or when the running callback returns), a
node's ``on_stop(spin_once)`` then sends its last answers, and the context is shut down after the executor, so
no callback ever publishes on a dead context. A second signal while a callback still runs (launch's SIGTERM five
seconds after its SIGINT, during a diagnosis that takes longer) abandons that callback and ends the process at once
(exit 0, without the executor's and the context's shutdown).
"""
import contextlib
import gc
import os
import re
import signal
import sys
import tempfile
import types

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions


def spin_until_finished(executor, nodes, should_stop=lambda: False):
    # spin_once in a loop rather than spin(): lets `finished` end the run, and avoids the
    # EventsExecutor.spin() shutdown deadlock seen with rclpy 7.1 here.
    while rclpy.ok(context=executor.context) and not should_stop():
        if any(getattr(n, "finished", False) for n in nodes):
            return
        executor.spin_once(timeout_sec=0.1)


def freeze_start_up_objects() -> None:
    """Move everything built at start-up out of the collector's reach (gc.freeze): the loop's
    gen-2 collections then walk only what the loop allocates, not the node's models and modules,
    which shortens the pauses a 1 kHz loop sees as missed deadlines."""
    gc.collect()
    gc.freeze()


class SwitchInterval:
    """The interpreter's thread switch interval shortened while a real-time loop runs in this process, and
    given back when the last such loop stops (it is process-wide: an in-process graph or a test that ran a
    real-time node must not leave every later thread hand-off at 0.2 ms)."""

    _holders = 0
    _saved_s = None

    @classmethod
    def hold(cls, seconds: float) -> None:
        if cls._holders == 0:
            cls._saved_s = sys.getswitchinterval()
        cls._holders += 1
        sys.setswitchinterval(min(sys.getswitchinterval(), seconds))

    @classmethod
    def release(cls) -> None:
        if cls._holders == 0:
            return
        cls._holders -= 1
        if cls._holders == 0:
            sys.setswitchinterval(cls._saved_s)


_BUILT_IN = {"use_sim_time", "start_type_description_service"}   # every rclpy node has these


def _wants_help(args) -> bool:
    user = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    return "--help" in user or "-h" in user


def parameter_help(node) -> str:
    """The node's declared parameters as `--help` prints them."""
    lines = []
    for name in sorted(node._parameters):            # rclpy keeps declared parameters here
        if name in _BUILT_IN:
            continue
        desc = node.describe_parameter(name)
        param = node._parameters[name]
        shown = "(not set)" if param.type_ == param.Type.NOT_SET else repr(param.value)
        lines.append(f"  -p {name}:={shown}".ljust(44) + f" {desc.description}")
    return "\n".join(lines)


def _print_help(node_cls, exe: str) -> None:
    class _Described(node_cls):          # declare the parameters; a refusal of the defaults is fine here
        def __init__(self):
            try:
                super().__init__()
            except ValueError:
                pass

    node = _Described()
    doc = (sys.modules[node_cls.__module__].__doc__ or node_cls.__doc__ or "").strip().splitlines()
    print(f"usage: {exe} [--ros-args -p NAME:=VALUE ...]\n{doc[0] if doc else ''}\n\nparameters (defaults):")
    print(parameter_help(node))
    node.destroy_node()


def _flat(params: dict, prefix: str = "") -> set:
    """Parameter names of a ``ros__parameters`` mapping (nested mappings as dotted names)."""
    names = set()
    for key, value in params.items():
        name = f"{prefix}{key}"
        names |= _flat(value, name + ".") if isinstance(value, dict) else {name}
    return names


def _node_pattern_matches(pattern: str, fqn: str) -> bool:
    """rcl's node-name wildcards: ``*`` one token, ``**`` any number of them (``/**`` every node)."""
    tokens = [t for t in pattern.strip("/").split("/") if t]
    regex = "".join("(/[^/]+)*" if t == "**" else "/" + "[^/]*".join(map(re.escape, t.split("*")))
                    for t in tokens)
    return re.fullmatch(regex or "/", fqn) is not None


def _param_blocks(tree, path=()):
    """(node pattern, parameter names) of every ``ros__parameters`` block of a parameter file's mapping."""
    if not isinstance(tree, dict):
        return
    for key, value in tree.items():
        if key == "ros__parameters" and isinstance(value, dict):
            yield "/" + "/".join(p.strip("/") for p in path), _flat(value)
        elif isinstance(value, dict):
            yield from _param_blocks(value, path + (str(key),))


def override_sources(args, fqn: str) -> tuple[set, set]:
    """(named, shared): the parameter names ``args`` give the node ``fqn`` by name (``-p``, or a parameter
    file block naming the node) and those a shared file block gives (its pattern ends in a wildcard)."""
    import yaml
    named, shared, ros = set(), set(), False
    for i, arg in enumerate(args):
        if arg in ("--ros-args", "--"):
            ros = arg == "--ros-args"
        elif ros and arg in ("-p", "--param") and i + 1 < len(args) and ":=" in args[i + 1]:
            named.add(args[i + 1].split(":=", 1)[0].rsplit(":", 1)[-1])
        elif ros and arg == "--params-file" and i + 1 < len(args):
            try:
                with open(args[i + 1], encoding="utf-8") as f:
                    tree = yaml.safe_load(f)
            except (OSError, yaml.YAMLError):
                continue              # rcl has refused such a file already
            for pattern, names in _param_blocks(tree):
                if _node_pattern_matches(pattern, fqn):
                    (shared if "*" in pattern.rsplit("/", 1)[-1] else named).update(names)
    return named, shared


def _warn_unknown_overrides(node, args=()) -> None:
    undeclared = set(getattr(node, "_parameter_overrides", {})) - set(node._parameters)
    named, shared = override_sources(args, node.get_fully_qualified_name())
    unknown = sorted(n for n in undeclared if n in named or n not in shared)
    if unknown:
        node.get_logger().warning(f"unknown parameter(s) {', '.join(unknown)} ignored (known: "
                                  f"{', '.join(sorted(set(node._parameters) - _BUILT_IN)) or 'none'})")


@contextlib.contextmanager
def _stderr_held():
    """Hold what C code writes to stderr (fd 2) meanwhile; ``.text`` has it afterwards."""
    held = types.SimpleNamespace(text="")
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield held
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            held.text = tmp.read().decode(errors="replace")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def run_node(node_cls, argv=None) -> int:
    args = sys.argv if argv is None else argv
    exe = args[0].rsplit("/", 1)[-1] if args else node_cls.__name__
    try:
        with _stderr_held() as held:      # rcl logs a parse failure itself: keep it for the one line
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:              # malformed --ros-args, a missing or corrupt --params-file
        print(f"{exe}: bad ROS arguments: {_one_line(exc)}; expected --ros-args -p NAME:=VALUE ...",
              file=sys.stderr)
        return 2
    sys.stderr.write(held.text)
    stop = []

    def on_signal(*_):
        if stop:       # a second signal while a callback still runs (a long computation): give that one up
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)    # an exception raised here would unwind through the executor, which prints it
        stop.append(True)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        if _wants_help(args):
            _print_help(node_cls, exe)
            return 0
        try:
            node = node_cls()
        except ValueError as exc:
            print(f"{node_cls.__name__}: {_one_line(exc)}", file=sys.stderr)
            return 2
        except Exception as exc:          # a refusal the node did not phrase itself: still one line
            print(f"{node_cls.__name__}: cannot start: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
            return 2
        _warn_unknown_overrides(node, args)
        executor = EventsExecutor()
        executor.add_node(node)
        freeze_start_up_objects()
        try:
            spin_until_finished(executor, [node], lambda: bool(stop))
            if hasattr(node, "on_stop") and rclpy.ok():       # a node's last answers (an action's result)
                node.on_stop(lambda t: executor.spin_once(timeout_sec=t))
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception:
            if rclpy.ok():
                raise
            # SIGTERM/SIGINT shut the context down while a callback was publishing: a clean stop
        finally:
            executor.shutdown()
            node.destroy_node()
        return 0
    finally:
        rclpy.try_shutdown()
