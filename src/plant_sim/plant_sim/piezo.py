"""Piezoelectric actuator pair B/D of the vertical axis: range, dead time, hysteresis, amplifier.

Signal chain per control period (Hammerstein structure, a common piezo model):

    command V_B, V_D --[validate: NaN/inf held, clamp to +-150 V, counted]--
        --[Prandtl-Ishlinskii hysteresis per actuator, 10-12 % (section 6.3, Figs. 6.6/6.7)]--
        --[push-pull combination u = (H(V_D) - H(V_B)) / 2]--
        --[dead time, default 1 ms]--> drive [V] --> amplifier lag + mechanics (spindle_dynamics)

``command`` holds each period's command (zero-order hold); ``command_ramp`` interpolates from the
last command to the new one at every integration sub-step (a driver's linear set-point hold,
``machine.HOLDS``) and applies the chain above per sub-step.

Choices that matter:
* Push-pull (sections 6.2, 7.5.3): D pushes up, B down; u = (V_D - V_B) / 2, so V_D = +u, V_B = -u
  gives the single-voltage gain of Table 6.1 and the input of Appendix B.
* A non-finite command is never integrated (last valid voltage kept, ``nonfinite_count``); a finite
  one beyond +-150 V is clamped (``clamped_count``).
* Hysteresis weights in closed form: the virgin 0 -> 150 -> 0 V loop is ``hysteresis_pct`` wide, with
  unit least-squares slope at Table 6.1's voltages ("equivalent volts").
* 1 ms transport delay: with the 500 Hz mode it gives the ~2 ms command-to-displacement lag of
  section 6.3 and Appendix B's C B ~ 0. Amplifier: 1424 Hz first-order lag (section 6.5.3).

The reasoning behind each (figures, alternatives): ``docs/plant-model.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planer_tools.machine_facts import ACTUATOR_LIMIT_V

from .spindle_dynamics import _require

__all__ = ["PiezoConfig", "PrandtlIshlinskii", "PiezoActuators", "TABLE_6_1_VOLTAGES_V"]

TABLE_6_1_VOLTAGES_V = (40.0, 75.0, 76.0, 107.0, 124.0, 80.0, 83.0, 116.0, 117.0)  # |V| of Table 6.1


@dataclass(frozen=True)
class PiezoConfig:
    voltage_limit_v: float = ACTUATOR_LIMIT_V   # section 6.3: 0-150 V per actuator; +-150 V signed here
    hysteresis_pct: float = 11.0          # section 6.3: 10-12 %
    hysteresis_operators: int = 8
    input_delay_s: float = 1e-3           # section 6.3: ~2 ms total lag minus ~1 ms response
    amplifier_bandwidth_hz: float = 1424.0  # section 6.5.3 (Elmas 2008); 0 disables the lag

    def __post_init__(self):
        w = "PiezoConfig"
        v = self.voltage_limit_v
        _require(_num(v) and 0 < v <= 1000, w, "voltage_limit_v", v, "0 < value <= 1000 V (thesis: 150 V)")
        h = self.hysteresis_pct
        _require(_num(h) and 0 <= h <= 30, w, "hysteresis_pct", h, "0 <= value <= 30 % (thesis: 10-12 %)")
        n = self.hysteresis_operators
        _require(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 64, w, "hysteresis_operators", n,
                 "an integer 1..64")
        d = self.input_delay_s
        _require(_num(d) and 0 <= d <= 0.01, w, "input_delay_s", d, "0 <= value <= 0.01 s")
        b = self.amplifier_bandwidth_hz
        _require(_num(b) and b >= 0, w, "amplifier_bandwidth_hz", b, ">= 0 Hz (0 = no lag; thesis 1424 Hz)")

    @property
    def amplifier_time_constant_s(self) -> float:
        return 0.0 if self.amplifier_bandwidth_hz == 0 else 1.0 / (2 * math.pi * self.amplifier_bandwidth_hz)


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class PrandtlIshlinskii:
    """Prandtl-Ishlinskii operator y = w0 v + sum_j w_j play_{r_j}(v), one per channel.

    Thresholds r_j = j V / (n + 1), j = 1..n, equal weights w_j; w0 and w_j from ``hysteresis_pct``
    in closed form (see ``_weights``).  Play operators start relaxed (virgin state, p = 0).
    """

    def __init__(self, hysteresis_pct: float, v_max_v: float, n_operators: int = 8, channels: int = 2):
        self.v_max_v = float(v_max_v)
        self._args = (hysteresis_pct, v_max_v, n_operators)
        self.thresholds_v = np.arange(1, n_operators + 1) * self.v_max_v / (n_operators + 1)
        self.linear_weight, self.play_weight = self._weights(hysteresis_pct / 100.0)
        self._r = self.thresholds_v.tolist()
        self._p = [[0.0] * n_operators for _ in range(channels)]  # play states (pure Python: faster)
        self._last = [0.0] * channels
        self._y = [0.0] * channels

    def _virgin_loop(self, v_grid):
        """Ascending and descending branches of the virgin 0 -> V -> 0 loop for the play part."""
        r, vm = self.thresholds_v[None, :], self.v_max_v
        v = v_grid[:, None]
        up = np.maximum(v - r, 0.0).mean(axis=1)
        down = np.minimum(vm - r, v + r).mean(axis=1)
        return up, down

    def _weights(self, frac: float):
        if frac == 0:
            return 1.0, 0.0
        grid = np.linspace(0.0, self.v_max_v, 1501)
        up, down = self._virgin_loop(grid)
        width = float(np.max(down - up))                 # loop width of the mean play operator
        top = float(up[-1])                              # its output at V
        # frac = a width / ((1 - a) V + a top)  for weights w0 = 1 - a, w_j = a / n
        a = frac * self.v_max_v / (width + frac * (self.v_max_v - top))
        w0, wp = 1.0 - a, a
        # scale: unit least-squares slope of the virgin curve at Table 6.1's voltages
        vt = np.array(TABLE_6_1_VOLTAGES_V)
        vt = vt[vt <= self.v_max_v] if np.any(vt <= self.v_max_v) else np.array([self.v_max_v])
        yt = w0 * vt + wp * self._virgin_loop(vt)[0]
        scale = float(vt @ yt / (yt @ yt))
        n = self.thresholds_v.size
        return w0 * scale, wp * scale / n

    def reset(self) -> None:
        self._p = [[0.0] * len(self._r) for _ in self._p]
        self._last = [0.0] * len(self._last)
        self._y = [0.0] * len(self._y)

    def apply(self, values) -> list:
        """Advance every channel to its new input value; returns the outputs (list of floats)."""
        values = [float(x) for x in values]
        if values == self._last:
            return self._y
        w0, wp, r = self.linear_weight, self.play_weight, self._r
        y = []
        for v, p in zip(values, self._p):
            if wp:
                acc = 0.0
                for j, rj in enumerate(r):
                    pj = p[j]
                    lo = v - rj
                    if pj < lo:
                        pj = p[j] = lo
                    else:
                        hi = v + rj
                        if pj > hi:
                            pj = p[j] = hi
                    acc += pj
                y.append(w0 * v + wp * acc)
            else:
                y.append(w0 * v)
        self._last, self._y = values, y
        return y

    def hysteresis_pct_measured(self, n_points: int = 301) -> float:
        """Max loop width of a virgin 0 -> V -> 0 cycle in % of the output at V (fresh operator)."""
        op = PrandtlIshlinskii(*self._args, channels=1)
        grid = np.linspace(0.0, self.v_max_v, n_points)
        up = np.array([op.apply([v])[0] for v in grid])
        down = np.array([op.apply([v])[0] for v in grid[::-1]])[::-1]
        return float(100.0 * np.max(down - up) / up[-1])


class PiezoActuators:
    """Vertical actuator pair B (down) and D (up): validation, hysteresis, push-pull, dead time."""

    def __init__(self, config: PiezoConfig, control_period_s: float, integration_step_s: float):
        self.config = config
        n_sub = max(1, round(control_period_s / integration_step_s))
        delay_sub = round(config.input_delay_s / integration_step_s)
        _require(abs(delay_sub * integration_step_s - config.input_delay_s) < 1e-9, "PiezoConfig", "input_delay_s",
                 config.input_delay_s, f"a multiple of the integration step {integration_step_s} s")
        self.delay_periods, self.input_switch_substep = divmod(delay_sub, n_sub)
        self.substeps = n_sub
        self._ramp = np.arange(1, n_sub + 1) / n_sub          # ``command_ramp``: fraction reached per sub-step
        self._sub_fifo = np.zeros(delay_sub + n_sub)          # drives per sub-step, the dead time at their front
        self._fifo = [0.0] * (self.delay_periods + 2)
        self._hyst = PrandtlIshlinskii(config.hysteresis_pct, config.voltage_limit_v, config.hysteresis_operators)
        self._limit = config.voltage_limit_v
        self.applied_b_v = 0.0
        self.applied_d_v = 0.0
        self.clamped_count = 0
        self.nonfinite_count = 0

    @property
    def hysteresis(self) -> PrandtlIshlinskii:
        return self._hyst

    def _accept(self, value, held: float) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not math.isfinite(v):
            self.nonfinite_count += 1
            return held
        lim = self._limit
        if v > lim or v < -lim:
            self.clamped_count += 1
            return lim if v > 0 else -lim
        return v

    def command(self, voltage_b_v, voltage_d_v) -> tuple[float, float]:
        """Accept one control period's commands; return (drive_first_v, drive_second_v)."""
        vb = self.applied_b_v = self._accept(voltage_b_v, self.applied_b_v)
        vd = self.applied_d_v = self._accept(voltage_d_v, self.applied_d_v)
        hb, hd = self._hyst.apply((vb, vd))
        fifo = self._fifo
        fifo.append(0.5 * (hd - hb))  # push-pull, section 6.2
        del fifo[0]
        q = self.delay_periods
        return fifo[-2 - q], fifo[-1 - q]

    def command_ramp(self, voltage_b_v, voltage_d_v) -> np.ndarray:
        """Accept one control period's commands, interpolated linearly from the last accepted ones
        (the new ones reached at the period's last sub-step); hysteresis and push-pull at every
        sub-step, then the dead time.  Returns the drive held over each sub-step, shape (substeps,)."""
        pb, pd = self.applied_b_v, self.applied_d_v
        vb = self.applied_b_v = self._accept(voltage_b_v, pb)
        vd = self.applied_d_v = self._accept(voltage_d_v, pd)
        n, hyst, fifo = self.substeps, self._hyst, self._sub_fifo
        fifo[:-n] = fifo[n:]
        for j, f in enumerate(self._ramp.tolist()):
            hb, hd = hyst.apply((pb + f * (vb - pb), pd + f * (vd - pd)))
            fifo[fifo.size - n + j] = 0.5 * (hd - hb)            # push-pull, section 6.2
        return fifo[:n].copy()
