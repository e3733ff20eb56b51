"""One `main` for every node executable: init, build the node, spin, shut down cleanly.

Bad parameters (a ValueError from the node's constructor) are one line on stderr and exit 2,
never a traceback.  Start-up objects are frozen out of the garbage collector before spinning. Nodes with a ``finished`` attribute stop spinning once it becomes true.
"""
import gc
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor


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


def run_node(node_cls, argv=None) -> int:
    args = sys.argv if argv is None else argv
    rclpy.init(args=args)
    try:
        try:
            node = node_cls()
        except ValueError as exc:
            print(f"{node_cls.__name__}: {exc}", file=sys.stderr)
            return 2
        executor = EventsExecutor()
        executor.add_node(node)
        freeze_start_up_objects()
        try:
            spin_until_finished(executor, [node])
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown()
            node.destroy_node()
        return 0
    finally:
        rclpy.try_shutdown()
