"""One node's status on /diagnostics (diagnostic_updater's conventions, levels from ``diagnostics``).

``DiagnosticReporter(node, task, hardware_id, judge)`` publishes ``"<node>: <task>"`` at 1 Hz, and at
once (``check()``, after an event) when the level turns ERROR.  ``judge(advance)`` returns (level,
message, values dict); ``advance`` is True for the 1 Hz report, which starts the next window.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from . import contract
from . import diagnostics as diag

PERIOD_S = 1.0


class DiagnosticReporter:
    def __init__(self, node, task: str, hardware_id: str, judge, period_s: float = PERIOD_S):
        self.node, self.hardware_id, self._judge = node, hardware_id, judge
        self.name = diag.status_name(node.get_name(), task)
        self.level: int | None = None      # of the last status published
        self.pub = node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        node.create_timer(period_s, self.publish)

    def publish(self, advance: bool = True) -> None:
        self._send(*self._judge(advance))

    def check(self) -> None:
        """Publish now if the level turned ERROR since the last status (the window goes on)."""
        level, message, values = self._judge(False)
        if level == diag.ERROR and self.level != diag.ERROR:
            self._send(level, message, values)

    def _send(self, level: int, message: str, values: dict) -> None:
        self.level = level
        status = DiagnosticStatus(level=bytes([level]), name=self.name, hardware_id=self.hardware_id,
                                  message=message,
                                  values=[KeyValue(key=k, value=v) for k, v in diag.key_values(values)])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)
