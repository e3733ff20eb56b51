"""Does the driver report the voltages it applied?  If not, the controller uses the ones it commanded.

The driver contract asks every SpindleSample to say what was applied over the period it closes
(``applied_voltage_b_v/_d_v``, ``applied_source``, ``applied_command_index``); the estimator, the
online estimates and the identification sweep take those voltages instead of the ones meant.  A
driver that leaves the fields at their defaults reports 0 V applied, from "command 0", fresh,
forever: taken at its word, the sweep record is all zeros and ``Identify`` fails with a rank-0
controllability message that points the user at the wrong thing.

A sample k is judged when the controller answered sample k-1 (so a command was due for the period
k closes).  Its report follows the answered samples when

* ``applied_command_index`` <= k-1 (no command from the future);
* a ``fresh`` report names k-1, and its voltage is the one commanded (within ``tolerance_v``:
  the driver may clamp or quantise, never move it by volts);
* a ``predicted`` or ``held`` report names a command (index >= 0).

``window`` judged samples in a row that do not follow -> the reports are not trusted (``trusted``
False, the caller uses its commanded voltages, and reports it at ERROR naming the fields);
``window`` in a row that follow -> trusted again.  Plain Python, no rclpy.
"""
from __future__ import annotations

import math

__all__ = ["AppliedReportMonitor", "FIELDS"]

FIELDS = ("applied_voltage_b_v", "applied_voltage_d_v", "applied_source", "applied_command_index")
FRESH, PREDICTED, HELD, ZERO = 0, 1, 2, 3          # = SpindleSample.APPLIED_*


class AppliedReportMonitor:
    """Judges each sample's applied-voltage report (module docstring)."""

    def __init__(self, window: int = 10, tolerance_v: float = 1.0):
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"AppliedReportMonitor: window = {window!r}: expected an integer >= 1 (samples)")
        if not (math.isfinite(tolerance_v) and tolerance_v > 0):
            raise ValueError(f"AppliedReportMonitor: tolerance_v = {tolerance_v!r}: expected > 0 V")
        self.window, self.tolerance_v = window, float(tolerance_v)
        self.trusted = True
        self.changes = 0                   # times the verdict flipped (lost or back)
        self.problem = ""                  # why the latest judged report did not follow ('' = it did)
        self.last_problem = ""             # the latest report that did not follow
        self._run = 0                      # judged samples in a row against the current verdict
        self.judged = 0                    # samples judged so far
        self.changed_after = None          # ``judged`` when the verdict last flipped (None: never)

    def judge(self, sample_index: int, applied_command_index: int, applied_source: int, applied_u_v: float,
              answered_index: int | None, commanded_u_v: float | None) -> bool:
        """One sample's report; ``answered_index``/``commanded_u_v``: the newest sample this controller
        answered before it and the u it commanded then (None: none yet).  Returns ``trusted``."""
        k, m = int(sample_index), int(applied_command_index)
        if answered_index is None or answered_index != k - 1:
            return self.trusted            # no command was due from this controller for that period
        problem = ""
        self.judged += 1
        if m > k - 1:
            problem = f"applied_command_index {m} at sample {k}: a command not sent yet"
        elif applied_source == FRESH and m != k - 1:
            problem = f"applied_source fresh at sample {k} names command {m}, not {k - 1}"
        elif applied_source == FRESH and commanded_u_v is not None and \
                not abs(applied_u_v - commanded_u_v) <= self.tolerance_v:
            problem = (f"applied_source fresh at sample {k}: {applied_u_v!r} V applied, "
                       f"{commanded_u_v:.3f} V commanded")
        elif applied_source in (PREDICTED, HELD) and m < 0:
            problem = f"applied_source {applied_source} at sample {k} names no command"
        self.problem = problem
        if problem:
            self.last_problem = problem
        if bool(problem) == self.trusted:  # a judgement against the current verdict
            self._run += 1
            if self._run >= self.window:
                self.trusted = not self.trusted
                self.changes += 1
                self.changed_after = self.judged
                self._run = 0
        else:
            self._run = 0
        return self.trusted

    @property
    def report(self) -> str:
        """The ERROR to report while the reports are not trusted ('' when they are)."""
        if self.trusted:
            return ""
        return (f"the driver does not report the applied voltages ({', '.join(FIELDS)} do not follow the answered "
                f"samples: {self.last_problem}): using the commanded voltages")

    def reset(self) -> None:
        """A new driver or a restarted stream: trusted until judged otherwise."""
        self.trusted, self.problem, self.last_problem, self._run = True, "", "", 0
        self.judged, self.changed_after = 0, None
