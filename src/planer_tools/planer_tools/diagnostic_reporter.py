"""One node's status on /diagnostics, the one reporter every node uses (diagnostic_updater's conventions,
levels and rules from ``diagnostics``).

``DiagnosticReporter(node, task, hardware_id, judge)`` publishes ``"<node>: <task>"`` at 1 Hz, and at
once (``publish(advance=False)`` after an event, or ``check()``, when the level turned ERROR).
``judge(advance)`` returns (level, message, values: a dict or (key, value) pairs); ``advance`` is True for
the 1 Hz report, which starts the next window.  ``stamp`` (optional) gives the report's time (a
builtin_interfaces/Time), else the node's clock.  ``hardware_id`` may change (a camera's source).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from . import contract
from . import diagnostics as diag

PERIOD_S = 1.0


class DiagnosticReporter:
    def __init__(self, node, task: str, hardware_id: str, judge, period_s: float = PERIOD_S, stamp=None):
        self.node, self.hardware_id, self._judge = node, hardware_id, judge
        self._stamp = stamp or (lambda: node.get_clock().now().to_msg())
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

    def _send(self, level: int, message: str, values) -> None:
        self.level = level
        pairs = diag.key_values(values) if isinstance(values, dict) else values
        status = DiagnosticStatus(level=bytes([level]), name=self.name, hardware_id=self.hardware_id,
                                  message=message, values=[KeyValue(key=k, value=v) for k, v in pairs])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._stamp()
        self.pub.publish(msg)
