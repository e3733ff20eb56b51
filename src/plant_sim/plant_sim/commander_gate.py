"""The driver node's gate for commands: who may command, looked up in the ROS graph.

``commander.CommanderLock`` decides (plain Python); the gate feeds it the command topic's publishers from the
graph (polled every ``GRAPH_POLL_S``, and again at most every 20 ms when an unknown sender could lead: a
commander just discovered), logs each refused sender once, and has the driver report at once on
/diagnostics.
"""
from __future__ import annotations

import math
import time

from planer_tools import contract
from planer_tools.graph import publishers_on

GRAPH_POLL_S = 0.1        # how often the command topic's publishers are looked up [s]


class CommanderGate:
    """``obeys(msg)`` for ``node``'s current ``lock`` (``lock()`` returns it, None when unconfigured)."""

    def __init__(self, node, lock, report_now):
        self.node, self._lock, self._report_now = node, lock, report_now
        self.publishers, self.undiscovered, self._checked_s = set(), 0, -1.0
        self.intrusion_s, self._reported = -math.inf, set()   # the latest refused sender; those logged
        node.create_timer(GRAPH_POLL_S, self.poll)

    def clear(self) -> None:
        """Activate: the refused-sender state is forgotten."""
        self.intrusion_s, self._reported = -math.inf, set()

    def poll(self) -> None:
        """Refresh who publishes commands; release the lock when the locked commander has gone."""
        self.publishers, self.undiscovered = publishers_on(self.node, contract.ACTUATOR_COMMAND)
        self._checked_s = time.monotonic()
        lock = self._lock()
        if lock is not None and (gone := lock.release_if_gone(self.publishers, self.undiscovered)):
            self.node.get_logger().warning(f"commander {gone} left the graph: the next valid sender takes over")

    def obeys(self, msg) -> bool:
        lock = self._lock()
        expected = lock.configured or lock.locked
        could_lead = msg.commander and (not expected or msg.commander == expected)
        if could_lead and msg.commander not in self.publishers and time.monotonic() - self._checked_s > 0.02:
            self.poll()
        verdict = lock.check(msg.commander, self.publishers, self.undiscovered)
        if verdict.reason and verdict.apply:
            self.node.get_logger().info(f"commands: {verdict.reason}")
        if verdict.apply:
            return True
        self.intrusion_s = time.monotonic()
        name = msg.commander or "<unnamed>"
        if name not in self._reported:
            self._reported.add(name)
            self.node.get_logger().error(f"command from {name} refused: {verdict.reason}")
            self._report_now()              # at once, not at the next 1 Hz report
        return False
