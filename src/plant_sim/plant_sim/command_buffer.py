"""The driver's side of the command horizon: which voltages to apply over each control period.

At the tick that closes period n -> n+1 the driver applies, in this order:

1. **fresh**: the command answering sample n, if it arrived;
2. **predicted**: otherwise the newest command's horizon entry for sample n
   (``horizon[n - m - 1]`` for a command answering sample m < n);
3. **held**: otherwise, for a command without a horizon (or whose predictions ended, or that was
   refused), the last voltage until ``hold_periods`` periods have passed without a command's voltage;
4. **zero**: otherwise 0 V, reached through the slew limit; the step into it from a voltage
   other than 0 V is one driver watchdog trip (a controller that planned 0 V, e.g. while it
   identifies, has not tripped anything).

The envelope (the driver trusts no commander; each rule counted, ``envelope_counters``):

* a horizon longer than ``max_horizon_periods`` is cut there (``horizons_cut``);
* a horizon with a non-finite entry is refused whole (``horizons_refused``, ``last_refusal`` names
  the entry): the command's own voltages are used, as for a command without a horizon;
* a command whose own voltage is not finite is refused (``commands_refused``): the period is held,
  then 0 V, as if no command had come;
* predictions end (held, then 0 V) as soon as the measured speed leaves the speed the command was
  computed for by more than ``max_speed_deviation_pct`` (``predictions_ended_speed``), or a probe
  reading passes ``probe_limit_um`` (``predictions_ended_probe``): a prediction is open loop, valid
  only for the speed and the state it was computed for.

Predicted, held and zero voltages are clamped to the rated range and slew-limited from the
voltage applied before, like the controller's own output (a fresh command has been limited by its
controller; the plant core still clamps and counts anything out of range).  Plain Python, no
rclpy: the simulated plant and any hardware driver can use it, and tests check it directly.
"""
from __future__ import annotations

import math

import numpy as np

from planer_tools.machine_facts import ACTUATOR_LIMIT_V

__all__ = ["CommandBuffer", "FRESH", "PREDICTED", "HELD", "ZERO", "SOURCES", "ENVELOPE_COUNTERS",
           "MAX_HORIZON_PERIODS", "MAX_SPEED_DEVIATION_PCT", "PROBE_LIMIT_UM"]

FRESH, PREDICTED, HELD, ZERO = 0, 1, 2, 3          # = SpindleSample.APPLIED_*
SOURCES = ("fresh", "predicted", "held", "zero")
ENVELOPE_COUNTERS = ("horizons_cut", "horizons_refused", "commands_refused", "predictions_ended_speed",
                     "predictions_ended_probe")
# Defaults of the envelope; why these values: README, "Driver boundary", and docs/envelope.md.
MAX_HORIZON_PERIODS = 300        # the longest stalls measured on this host class (soaks) are covered
MAX_SPEED_DEVIATION_PCT = 0.5    # 360 deg x f x H T x 0.5 % < 60 deg up to 6000 rpm at H T = 0.3 s
PROBE_LIMIT_UM = 50.0            # front bearing: far beyond any vibration or target the rig reaches
_NEVER = -(1 << 62)              # ``_hold_from`` when nothing may be held


def _as_array(values) -> np.ndarray:
    """A horizon as a float64 array (no copy for the messages' array.array('d') or an ndarray)."""
    if isinstance(values, np.ndarray):
        return values.astype(np.float64, copy=False).ravel()
    try:
        return np.frombuffer(values, dtype=np.float64)          # array.array('d'), bytes-like
    except (TypeError, ValueError):
        return np.asarray(list(values), dtype=np.float64)


def _first_nonfinite(h: np.ndarray) -> int:
    """Index of the first non-finite entry of ``h``, -1 if none."""
    if h.size == 0 or np.isfinite(h.sum()):      # one pass: the sum is finite only if every entry is
        if h.size == 0 or np.isfinite(h).all():  # (+inf and -inf sum to NaN; a finite overflow is rare)
            return -1
    bad = np.flatnonzero(~np.isfinite(h))
    return int(bad[0]) if bad.size else -1


class CommandBuffer:
    """Newest command and its horizon; ``voltages_for(n)`` picks what to apply (module docstring).

    Parameters
    ----------
    voltage_limit_v : float
        Rated range, +-V (150 V, section 6.3).
    slew_v_per_period : float
        Largest change per period for predicted, held and zero voltages (100 V at 1e5 V/s, 1 kHz).
    hold_periods : int
        The period this many after the last command's voltage is at 0 V (>= 1).
    max_horizon_periods : int or None
        Predicted periods per command at most (>= 0; 0 = predictions never applied); None = no cap.
    max_speed_deviation_pct : float or None
        Predictions end when the measured speed leaves the command's speed by more (> 0 %); None = off.
    probe_limit_um : float or None
        Predictions end when a probe reading's magnitude passes this (> 0 um); None = off.
    """

    def __init__(self, voltage_limit_v: float = ACTUATOR_LIMIT_V, slew_v_per_period: float = 100.0,
                 hold_periods: int = 5,
                 max_horizon_periods: int | None = MAX_HORIZON_PERIODS,
                 max_speed_deviation_pct: float | None = MAX_SPEED_DEVIATION_PCT,
                 probe_limit_um: float | None = PROBE_LIMIT_UM):
        if not (math.isfinite(voltage_limit_v) and voltage_limit_v > 0):
            raise ValueError(f"CommandBuffer: voltage_limit_v = {voltage_limit_v!r}: expected > 0 V")
        if not (math.isfinite(slew_v_per_period) and slew_v_per_period > 0):
            raise ValueError(f"CommandBuffer: slew_v_per_period = {slew_v_per_period!r}: expected > 0 V")
        if not (isinstance(hold_periods, int) and hold_periods >= 1):
            raise ValueError(f"CommandBuffer: hold_periods = {hold_periods!r}: expected an integer >= 1")
        if max_horizon_periods is not None and not (isinstance(max_horizon_periods, int)
                                                    and not isinstance(max_horizon_periods, bool)
                                                    and max_horizon_periods >= 0):
            raise ValueError(f"CommandBuffer: max_horizon_periods = {max_horizon_periods!r}: expected an integer "
                             ">= 0 (or None: no cap)")
        for name, v in (("max_speed_deviation_pct", max_speed_deviation_pct), ("probe_limit_um", probe_limit_um)):
            if v is not None and not (isinstance(v, (int, float)) and v > 0 and not math.isnan(v)):
                raise ValueError(f"CommandBuffer: {name} = {v!r}: expected > 0 (or None: off)")
        self.limit_v = float(voltage_limit_v)
        self.slew_v = float(slew_v_per_period)
        self.hold_periods = hold_periods
        self.max_horizon = max_horizon_periods
        self.speed_tol = None if max_speed_deviation_pct is None else 0.01 * float(max_speed_deviation_pct)
        self.probe_limit_um = None if probe_limit_um is None else float(probe_limit_um)
        self.index = -1                      # sample_index the newest command answers (-1 = none yet)
        self._v = (0.0, 0.0)                 # its voltages; None: refused (held, then 0 V)
        self._hb = self._hd = np.zeros(0)
        self._speed_rpm = 0.0                # the speed it was computed for (0 = unknown)
        self._hold_from = -1                 # the last period that had a command's voltage (held after it)
        self._predicting = False             # its horizon still applies (no envelope rule ended it)
        self.applied = (0.0, 0.0)            # the voltages applied over the last period
        self.counts = [0, 0, 0, 0]           # periods per source (FRESH, PREDICTED, HELD, ZERO)
        self.watchdog_trips = 0
        self.envelope = dict.fromkeys(ENVELOPE_COUNTERS, 0)
        self.last_refusal = ""               # what the latest refused command or horizon had ('' = none)
        self._last_source = ZERO          # no trip before the first command

    def offer(self, index: int, voltage_b_v: float, voltage_d_v: float, horizon_b_v=(), horizon_d_v=(),
              speed_rpm: float = 0.0, answered_speed_rpm: float = 0.0) -> bool:
        """A command answering sample ``index``, computed for ``speed_rpm`` (0 = unknown: then the speed
        ``answered_speed_rpm`` the answered sample reported; both unknown: no speed rule for it); kept if
        newer than the one held (returns whether). A refused command or horizon still replaces the older
        one (module docstring)."""
        if index <= self.index:
            return False
        self.index = int(index)
        self._hold_from = self.index
        self._hb = self._hd = np.zeros(0)
        self._predicting = False
        speed = speed_rpm if math.isfinite(speed_rpm) and speed_rpm > 0 else answered_speed_rpm
        self._speed_rpm = float(speed) if math.isfinite(speed) and speed > 0 else 0.0
        if not (math.isfinite(voltage_b_v) and math.isfinite(voltage_d_v)):
            self._v = None
            self._hold_from = self.index - 1
            self.envelope["commands_refused"] += 1
            self.last_refusal = (f"command {index}: voltage_b_v = {voltage_b_v!r}, voltage_d_v = {voltage_d_v!r}: "
                                 "not finite, refused (held, then 0 V)")
            return True
        self._v = (float(voltage_b_v), float(voltage_d_v))
        hb, hd = _as_array(horizon_b_v), _as_array(horizon_d_v)
        n = min(hb.size, hd.size)
        for name, h in (("horizon_voltage_b_v", hb), ("horizon_voltage_d_v", hd)):
            if (i := _first_nonfinite(h)) >= 0:
                self.envelope["horizons_refused"] += 1
                self.last_refusal = (f"command {index}: {name}[{i}] = {float(h[i])!r} is not finite: its horizon "
                                     f"({h.size} entries) refused, its own voltages applied")
                return True
        if self.max_horizon is not None and n > self.max_horizon:
            n = self.max_horizon
            self.envelope["horizons_cut"] += 1
        self._hb, self._hd = hb[:n], hd[:n]
        self._predicting = n > 0
        return True

    def voltages_for(self, n: int, speed_rpm: float | None = None, probe_um: float | None = None) -> tuple:
        """(V_B, V_D, source, command index) to apply over period n -> n+1; counts the source.

        ``speed_rpm``, ``probe_um``: the speed and the largest probe magnitude the driver measured at
        sample n (None: not measured, the rule is not checked; NaN: measured but invalid, predictions
        end)."""
        m = self.index
        if self._predicting and 0 <= m < n:
            if n - m > self._hb.size:
                self._predicting, self._hold_from = False, _NEVER    # used up: 0 V, as the driver watchdog
            else:
                self._check_envelope(n, speed_rpm, probe_um)
        if m == n and self._v is not None:
            vb, vd = self._v
            src = FRESH
        elif self._predicting and 0 <= m < n:
            vb, vd = self._limited(float(self._hb[n - m - 1]), float(self._hd[n - m - 1]))
            src = PREDICTED
        elif 0 <= m <= n and not self._predicting and n - self._hold_from < self.hold_periods:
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

    def _check_envelope(self, n: int, speed_rpm, probe_um) -> None:
        """End the predictions of the newest command when the measured speed or a probe leaves the envelope."""
        reason = None
        if speed_rpm is not None and self.speed_tol is not None:
            ref = self._speed_rpm
            if ref > 0 and not abs(speed_rpm - ref) <= self.speed_tol * ref:     # NaN: ends too
                reason = "predictions_ended_speed"
        if reason is None and probe_um is not None and self.probe_limit_um is not None \
                and not abs(probe_um) <= self.probe_limit_um:
            reason = "predictions_ended_probe"
        if reason is not None:
            self._predicting = False
            self._hold_from = n - 1              # the last predicted period: held after it, then 0 V
            self.envelope[reason] += 1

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
        self._v, self._hb, self._hd = (0.0, 0.0), np.zeros(0), np.zeros(0)
        self._predicting = False
        self.index = self._hold_from = -1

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

    def envelope_counters(self) -> dict:
        """How often each envelope rule acted (module docstring)."""
        return dict(self.envelope)
