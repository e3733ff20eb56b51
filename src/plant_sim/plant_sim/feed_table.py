"""Feed table: ball-screw axis with speed ramp, speed limit and its own linear encoder (section 6.4).

* Speed ramp: the feed motor reaches 3000 rpm = 500 mm/s "in 50 ms or less", i.e. 10000 mm/s^2
  (section 6.4).  The table ramps at constant acceleration ``acceleration_mm_s2``; by default
  max(10000, max_speed / 50 ms), so any set speed is reached in at most 50 ms.
* Speed limit: 500 mm/s on the rig ("could not be driven faster than 500 mm/s without causing
  the whole system to vibrate", section 6.4).  ``max_speed_mm_s`` may be raised up to
  1670 mm/s; a set speed beyond the configured limit is refused (``FeedSpeedError``), never
  clamped.  Note: the ball screw (10 mm lead, 8000 rpm motor) gives 1333 mm/s in theory and the
  90 mm run-up allows 1341.6 mm/s (section 6.4); 1670 mm/s is the project's upper bound, not a
  rig figure.
* Linear encoder: the thesis does not state the feed-table encoder resolution.  We choose
  0.01 mm/count (1000 counts per 10 mm screw revolution, section 6.4).  The 0.2425 px/count of
  section 4.6.1 belongs to the chapter-4 conveyor's rotary encoder; with that camera's
  12.67 px/mm (659 px over 52 mm, Appendix A) it means 0.0191 mm/count - a different machine.
  ``position_count = floor(position_mm / mm_per_count)``, zero at power-on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .spindle_dynamics import PlantConfigError, _require

__all__ = ["FeedTableConfig", "FeedTable", "FeedSpeedError", "FeedState",
           "RIG_MAX_FEED_MM_S", "ABSOLUTE_MAX_FEED_MM_S", "MAX_RAMP_S"]

RIG_MAX_FEED_MM_S = 500.0        # section 6.4
ABSOLUTE_MAX_FEED_MM_S = 1670.0  # project limit
MAX_RAMP_S = 0.05                # section 6.4
RIG_ACCELERATION_MM_S2 = 10000.0  # section 6.4


class FeedSpeedError(PlantConfigError):
    """A feed speed set-point the table refuses."""


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class FeedTableConfig:
    max_speed_mm_s: float = RIG_MAX_FEED_MM_S
    acceleration_mm_s2: float | None = None  # None: max(10000, max_speed / 0.05 s)
    mm_per_count: float = 0.01

    def __post_init__(self):
        w = "FeedTableConfig"
        v = self.max_speed_mm_s
        _require(_num(v) and 0 < v <= ABSOLUTE_MAX_FEED_MM_S, w, "max_speed_mm_s", v,
                 f"0 < value <= {ABSOLUTE_MAX_FEED_MM_S} mm/s (rig: {RIG_MAX_FEED_MM_S})")
        a = self.acceleration_mm_s2
        if a is not None:
            _require(_num(a) and a > 0, w, "acceleration_mm_s2", a, "a finite value > 0 or None")
            _require(v / a <= MAX_RAMP_S + 1e-12, w, "acceleration_mm_s2", a,
                     f">= {v / MAX_RAMP_S:g} mm/s^2 so that {v:g} mm/s is reached in <= 50 ms (section 6.4)")
        r = self.mm_per_count
        _require(_num(r) and r > 0, w, "mm_per_count", r, "a finite value > 0 mm")

    @property
    def acceleration(self) -> float:
        if self.acceleration_mm_s2 is not None:
            return float(self.acceleration_mm_s2)
        return max(RIG_ACCELERATION_MM_S2, self.max_speed_mm_s / MAX_RAMP_S)


@dataclass(frozen=True)
class FeedState:
    time_s: float
    position_mm: float
    position_count: int
    speed_mm_s: float
    set_speed_mm_s: float
    at_speed: bool


class FeedTable:
    """Constant-acceleration speed ramp; exact kinematics for any step length."""

    def __init__(self, config: FeedTableConfig | None = None):
        self.config = config if config is not None else FeedTableConfig()
        self._acc = self.config.acceleration
        self.time_s = 0.0
        self.position_mm = 0.0
        self.speed_mm_s = 0.0
        self.set_speed_mm_s = 0.0

    def set_speed(self, speed_mm_s: float) -> None:
        """New feed speed set-point (negative = return stroke); refused beyond the limit."""
        lim = self.config.max_speed_mm_s
        if not _num(speed_mm_s) or abs(speed_mm_s) > lim:
            raise FeedSpeedError("FeedTable", "set_speed.speed_mm_s", speed_mm_s,
                                 f"a finite speed with |speed| <= {lim:g} mm/s (section 6.4; max_speed_mm_s)")
        self.set_speed_mm_s = float(speed_mm_s)

    @property
    def position_count(self) -> int:
        return math.floor(self.position_mm / self.config.mm_per_count + 1e-9)

    @property
    def ramp_time_s(self) -> float:
        """Time still needed to reach the set speed."""
        return abs(self.set_speed_mm_s - self.speed_mm_s) / self._acc

    def step(self, dt_s: float) -> FeedState:
        """Advance by ``dt_s`` and return the new state."""
        if not (_num(dt_s) and dt_s >= 0):
            raise PlantConfigError("FeedTable", "step.dt_s", dt_s, "a finite time step >= 0 s")
        self.advance(dt_s)
        return self.state()

    def advance(self, dt_s: float) -> None:
        """``step`` without validation or a state object (the machine's per-sample path)."""
        v0, vt, a = self.speed_mm_s, self.set_speed_mm_s, self._acc
        dv = vt - v0
        t_ramp = abs(dv) / a
        if t_ramp > dt_s * (1.0 + 1e-9):  # (tolerance: floating-point sums of dt)
            acc = math.copysign(a, dv) if dv else 0.0
            self.position_mm += v0 * dt_s + 0.5 * acc * dt_s * dt_s
            self.speed_mm_s = v0 + acc * dt_s
        else:
            self.position_mm += 0.5 * (v0 + vt) * t_ramp + vt * (dt_s - t_ramp)
            self.speed_mm_s = vt
        self.time_s += dt_s

    def state(self) -> FeedState:
        return FeedState(self.time_s, self.position_mm, self.position_count, self.speed_mm_s,
                         self.set_speed_mm_s, self.speed_mm_s == self.set_speed_mm_s)
