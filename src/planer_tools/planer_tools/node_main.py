"""One `main` for every node executable: init, build the node, spin, shut down cleanly.

Bad parameters (a ValueError from the node's constructor) are one line on stderr and exit 2,
never a traceback.  ``--help`` lists the node's parameters (name, default, description) and exits 0.
Parameters given on the command line that the node does not declare are named in a warning (a
typo would otherwise be silently ignored by rclpy).  Start-up objects are frozen out of the garbage
collector before spinning.  SIGINT/SIGTERM end the node quietly with exit 0: the signal only asks
the spin loop to stop (within its 0.1 s wait, or when the running callback returns), a node's
``on_stop(spin_once)`` then sends its last answers, and the context is shut down after the executor,
so no callback ever publishes on a dead context.
"""
import contextlib
import gc
import os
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


def _warn_unknown_overrides(node) -> None:
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - set(node._parameters))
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
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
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
        _warn_unknown_overrides(node)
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
