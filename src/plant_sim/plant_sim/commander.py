"""The driver obeys one commander: which sender's ``ActuatorCommand`` may move the actuators.

Driver contract (README, "One commander"): every command names its sender (``ActuatorCommand.commander``,
the node's fully qualified name). The driver locks onto the sender of the first valid command after it
starts (or onto the configured name only) and from then on never applies a command from anyone else; each
such command is refused and counted under the name it carries. A claimed name must also be a node that
publishes on the command topic in the ROS graph, so a typo or an invented name is refused too. The lock is
handed over explicitly: only when the locked node has left the graph (stopped, restarted) does the next
valid sender take over, and the hand-over is counted.

What this does not protect against: a node that publishes on the command topic under the same node name
as the locked commander (names are not authenticated; rclpy gives no publisher identity with a message).
Authentication needs DDS security (SROS2), see the README.
"""
from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["CommanderLock", "Verdict"]


@dataclass(frozen=True)
class Verdict:
    """``apply``: the command may move the actuators; otherwise ``reason`` says why not."""

    apply: bool
    reason: str = ""


@dataclass
class CommanderLock:
    """Which sender the driver obeys. ``configured``: obey only this name ('' = the first); a relative one is
    in the driver's ``namespace``, as ROS resolves names."""

    configured: str = ""
    locked: str = ""
    handovers: int = 0
    refused: dict = field(default_factory=dict)     # claimed name -> commands refused
    refused_total: int = 0
    namespace: str = "/"

    def __post_init__(self):
        if self.configured and not self.configured.startswith("/"):
            self.configured = f"{self.namespace.rstrip('/')}/{self.configured}"

    def check(self, claimed: str, publishers, undiscovered: int = 0) -> Verdict:
        """Judge one command whose sender says it is ``claimed``; ``publishers``: the fully qualified names of
        the nodes publishing on the command topic now (from the graph); ``undiscovered``: publishers whose
        node the graph does not know yet (the claim may be one of them: not refused for its name then)."""
        if not claimed:
            return self._refuse("<unnamed>", "the command names no commander")
        if self.configured and claimed != self.configured:
            return self._refuse(claimed, f"the driver obeys {self.configured} only (configured)")
        if self.locked and claimed != self.locked:
            return self._refuse(claimed, f"the driver obeys {self.locked}")
        if claimed not in publishers and not undiscovered:
            return self._refuse(claimed, f"{claimed} does not publish on the command topic (name not on the graph)")
        if not self.locked:
            self.locked = claimed
            return Verdict(True, f"locked onto {claimed}")
        return Verdict(True)

    def release_if_gone(self, publishers, undiscovered: int = 0) -> str:
        """Release the lock when the locked commander no longer publishes; returns its name ('' if kept)."""
        if self.locked and self.locked not in publishers and not undiscovered:
            gone, self.locked = self.locked, ""
            self.handovers += 1
            return gone
        return ""

    def _refuse(self, name: str, reason: str) -> Verdict:
        self.refused[name] = self.refused.get(name, 0) + 1
        self.refused_total += 1
        return Verdict(False, reason)
