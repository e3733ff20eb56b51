"""The driver's side of the command horizon: which voltages to apply over each control period.

At the tick that closes period n -> n+1 the driver applies, in this order:

1. **fresh**: the command answering sample n, if it arrived;
2. **predicted**: otherwise the newest command's horizon entry for sample n
   (``horizon[n - m - 1]`` for a command answering sample m < n);
3. **held**: otherwise, for a command without a horizon, the last voltage until
   ``hold_periods`` periods have passed without a command (the behaviour without a horizon);
4. **zero**: otherwise 0 V, reached through the slew limit; the step into it from a voltage
   other than 0 V is one driver watchdog trip (a controller that planned 0 V, e.g. while it
   identifies, has not tripped anything).

Predicted, held and zero voltages are clamped to the rated range and slew-limited from the
voltage applied before, like the controller's own output (a fresh command has been limited by its
controller; the plant core still clamps and counts anything out of range).  Plain Python, no
rclpy: the simulated plant and any hardware driver can use it, and tests check it directly.
"""
from __future__ import annotations

import math

__all__ = ["CommandBuffer", "FRESH", "PREDICTED", "HELD", "ZERO", "SOURCES"]

FRESH, PREDICTED, HELD, ZERO = 0, 1, 2, 3          # = SpindleSample.APPLIED_*
SOURCES = ("fresh", "predicted", "held", "zero")


class CommandBuffer:
    """Newest command and its horizon; ``voltages_for(n)`` picks what to apply (module docstring).

    Parameters
    ----------
    voltage_limit_v : float
        Rated range, +-V (150 V, section 6.3).
    slew_v_per_period : float
        Largest change per period for predicted, held and zero voltages (100 V at 1e5 V/s, 1 kHz).
    hold_periods : int
        The period this many after the last command without a horizon is at 0 V (>= 1).
    """

    def __init__(self, voltage_limit_v: float = 150.0, slew_v_per_period: float = 100.0, hold_periods: int = 5):
        if not (math.isfinite(voltage_limit_v) and voltage_limit_v > 0):
            raise ValueError(f"CommandBuffer: voltage_limit_v = {voltage_limit_v!r}: expected > 0 V")
        if not (math.isfinite(slew_v_per_period) and slew_v_per_period > 0):
            raise ValueError(f"CommandBuffer: slew_v_per_period = {slew_v_per_period!r}: expected > 0 V")
        if not (isinstance(hold_periods, int) and hold_periods >= 1):
            raise ValueError(f"CommandBuffer: hold_periods = {hold_periods!r}: expected an integer >= 1")
        self.limit_v = float(voltage_limit_v)
        self.slew_v = float(slew_v_per_period)
        self.hold_periods = hold_periods
        self.index = -1                      # sample_index the newest command answers (-1 = none yet)
        self._v = (0.0, 0.0)
        self._hb: list = []
        self._hd: list = []
        self.applied = (0.0, 0.0)            # the voltages applied over the last period
        self.counts = [0, 0, 0, 0]           # periods per source (FRESH, PREDICTED, HELD, ZERO)
        self.watchdog_trips = 0
        self._last_source = ZERO          # no trip before the first command

    def offer(self, index: int, voltage_b_v: float, voltage_d_v: float, horizon_b_v=(), horizon_d_v=()) -> bool:
        """A command answering sample ``index``; kept if newer than the one held (returns whether)."""
        if index <= self.index:
            return False
        n = min(len(horizon_b_v), len(horizon_d_v))
        self.index = int(index)
        self._v = (voltage_b_v, voltage_d_v)
        self._hb = list(horizon_b_v[:n])
        self._hd = list(horizon_d_v[:n])
        return True

    def voltages_for(self, n: int) -> tuple:
        """(V_B, V_D, source, command index) to apply over period n -> n+1; counts the source."""
        m = self.index
        if m == n:
            vb, vd = self._v
            src = FRESH
        elif 0 <= m < n and n - m <= len(self._hb):
            vb, vd = self._limited(self._hb[n - m - 1], self._hd[n - m - 1])
            src = PREDICTED
        elif 0 <= m < n and not self._hb and n - m < self.hold_periods:
            vb, vd = self._limited(*self.applied)
            src = HELD
        else:
            vb, vd = self._limited(0.0, 0.0)
            src = ZERO
            if self._last_source != ZERO and self.applied != (0.0, 0.0):
                self.watchdog_trips += 1         # the driver had to take the actuators to 0 V itself
        self.counts[src] += 1
        self._last_source = src
        self.applied = (vb, vd)
        return vb, vd, src, m

    def zero_for(self, n: int) -> tuple:
        """(V_B, V_D, ZERO, command index) for period n of a disarmed driver: 0 V through the slew limit
        whatever the commands; counted as a zero period, never a watchdog trip (the driver chose it)."""
        vb, vd = self._limited(0.0, 0.0)
        self.counts[ZERO] += 1
        self._last_source = ZERO
        self.applied = (vb, vd)
        return vb, vd, ZERO, self.index

    def forget(self) -> None:
        """Drop the newest command and its horizon (re-armed: no voltage from before applies again)."""
        self._v, self._hb, self._hd = (0.0, 0.0), [], []
        self.index = -1

    def _limited(self, vb: float, vd: float) -> tuple:
        return self._one(vb, self.applied[0]), self._one(vd, self.applied[1])

    def _one(self, v: float, prev: float) -> float:
        if v != v:
            v = prev                         # NaN: hold
        lim, s = self.limit_v, self.slew_v
        v = lim if v > lim else (-lim if v < -lim else v)
        prev = lim if prev > lim else (-lim if prev < -lim else prev)
        if v - prev > s:
            return prev + s
        if prev - v > s:
            return prev - s
        return v

    def record_applied(self, voltage_b_v: float, voltage_d_v: float) -> None:
        """What the actuators really got (after the plant's own clamp): the next slew start."""
        self.applied = (voltage_b_v, voltage_d_v)

    def counters(self) -> dict:
        return {name: self.counts[i] for i, name in enumerate(SOURCES)} | {"driver_watchdog_trips":
                                                                          self.watchdog_trips}
