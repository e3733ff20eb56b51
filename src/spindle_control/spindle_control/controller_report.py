"""The controller's diagnostic ("lqg_controller: control"), judged without ROS.

``ControllerReport`` keeps the report window (samples handled, saturations and dropouts at its start) and
turns a ``ControllerStatus`` and what the node saw (sample times, rivals, the driver's reports) into
(level, message, values) for ``planer_tools.diagnostic_reporter``.  The level rules are
``planer_tools.diagnostics.controller_level`` (ERROR in fault, STALE without a sample for 1 s, WARN while
saturating or off rate); a problem the node names (applied reports not followed, a second driver) makes it
ERROR with the problem first.  ``fault_news`` says once per fault that it should go out at once.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from planer_tools import diagnostics as diag

from .controller_io import ControllerStatus, Mode

__all__ = ["ControllerReport", "NodeView"]


@dataclass(frozen=True)
class NodeView:
    """What the node adds to the core's status: its counts, the stream's timing and the graph."""

    commands: int                    # samples answered
    caught_up: int                   # samples taken while behind (estimator update, no answer)
    since_sample_s: float | None     # seconds since the newest sample (None: none yet)
    rate_checked: bool               # the wall-clock watchdog is on (real time): the rate is judged
    expected_rate_hz: float = 1000.0  # 1 / control period
    rivals: tuple = ()               # other publishers on the command topic
    driver_commander: str = ""       # whom the driver obeys, from the latest sample
    problems: tuple = ()             # problems the node found (each makes the report ERROR)
    applied_followed: bool = True    # the driver's applied-voltage reports are taken
    identification: str = "none"     # IdentificationJob.state(controller)


class ControllerReport:
    """Report windows of one node's controller; a window runs from one 1 Hz report to the next (the
    counts go on across lifecycle transitions, so the first window after an activation spans the pause)."""

    def __init__(self):
        self._base = (time.monotonic(), 0, 0, 0)   # window start: time, samples handled, saturations, dropouts
        self._fault_sent = False

    def fault_news(self, mode: Mode) -> bool:
        """True once when ``mode`` turned FAULT (to be reported at once); False again until the next fault."""
        if mode is not Mode.FAULT:
            self._fault_sent = False
            return False
        news, self._fault_sent = not self._fault_sent, True
        return news

    def rearm(self) -> None:
        """The node cleared the fault itself (activate): the next fault is news again."""
        self._fault_sent = False

    def judge(self, st: ControllerStatus, view: NodeView, identification_message: str = "",
              advance: bool = True) -> tuple:
        """(level, message, values) of the active controller; ``advance``: the 1 Hz report, a new window."""
        now = time.monotonic()
        handled = view.commands + view.caught_up
        t0, handled0, sat0, drop0 = self._base
        if advance:
            self._base = (now, handled, st.saturation_count, st.dropouts)
        window = diag.ControllerWindow(
            mode=str(st.mode), fault_reason=st.fault_reason, window_s=max(now - t0, 1e-6), samples=handled - handled0,
            since_sample_s=view.since_sample_s, expected_rate_hz=view.expected_rate_hz,
            rate_checked=view.rate_checked, saturations=st.saturation_count - sat0, dropouts=st.dropouts - drop0,
            rivals=tuple(view.rivals))
        level, message = diag.controller_level(window)
        for problem in filter(None, view.problems):
            level, message = diag.ERROR, f"{problem}; " + message
        return level, message, {
            "mode": str(st.mode), "fault_reason": st.fault_reason or "none",
            "last_fault_reason": st.last_fault_reason or "none",
            "samples_processed": st.samples_processed, "samples_in_window": window.samples,
            "window_s": window.window_s, "sample_rate_hz": window.rate_hz,
            "expected_rate_hz": window.expected_rate_hz,
            "rate_checked": window.rate_checked,
            "since_last_sample_s": "never" if window.since_sample_s is None else window.since_sample_s,
            "saturation_count": st.saturation_count, "saturations_in_window": window.saturations,
            "dropouts": st.dropouts, "dropouts_in_window": window.dropouts,
            "watchdog_trips": st.watchdog_trips, "rearms": st.rearms,
            "identification": view.identification,
            "identification_message": identification_message or "none",
            "model_revision": st.model_revision, "gain_revision": st.gain_revision,
            "reference_revision": st.reference_revision, "rejected_references": st.rejected_references,
            "rms_tracking_error_um": st.rms_tracking_error_um, "index_seen": st.index_seen, "rpm": st.rpm,
            "commands": view.commands, "caught_up": view.caught_up,
            "rival_commanders": tuple(view.rivals), "driver_commander": view.driver_commander or "none",
            "applied_reports": "followed" if view.applied_followed else "not followed: commanded voltages used",
        }

    @staticmethod
    def inactive(state_label: str, last_voltage_v: float, view: NodeView) -> tuple:
        """(level, message, values) while not active (lifecycle): OK, nothing is commanded."""
        return diag.OK, f"{state_label} (lifecycle): answering every sample with 0 V", {
            "lifecycle_state": state_label, "last_voltage_v": last_voltage_v, "commands": view.commands,
            "driver_commander": view.driver_commander or "none"}
