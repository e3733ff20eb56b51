"""The identification excitation (section 6.5.3): a linear sine sweep, played at the control rate.

0 -> 1 kHz at 0.5 kHz/s, 25 V, 6 s, 1 kHz: a 2 s up-chirp repeated three times (the thesis'
own reading of "0.5 kHz/s for 6 s").  Commanded at 1 kHz the 500-1000 Hz half of each chirp
aliases, so the actuators receive 0 -> 500 -> 0 Hz every 2 s; ``sweep_voltage_v`` generates
exactly that sequence.  Details: docs/controller/identification.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .plant_model import IdentificationError

__all__ = ["SweepConfig", "sweep_voltage_v"]


@dataclass(frozen=True)
class SweepConfig:
    """Section 6.5.3: 0-1 kHz linear sweep at 0.5 kHz/s, 25 V, 6 s (three 2 s chirps), 1 kHz."""

    amplitude_v: float = 25.0
    duration_s: float = 6.0
    max_hz: float = 1000.0
    rate_hz_per_s: float = 500.0
    sample_period_s: float = 1e-3
    orders: tuple = (2, 4, 6)
    order_gain_pct: float = 1.0
    zoh_inter_sample: bool = False     # no sub-period readings: the model's ZOH equivalent between the samples

    def __post_init__(self):
        def bad(name, expected):
            raise IdentificationError(f"SweepConfig.{name} = {getattr(self, name)!r}: expected {expected}")
        ok = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)  # noqa: E731
        if not (ok(self.amplitude_v) and 0 < self.amplitude_v <= 50):
            bad("amplitude_v", "0 < value <= 50 V (thesis: 25 V to protect the actuators)")
        if not (ok(self.duration_s) and 1.0 <= self.duration_s <= 60):
            bad("duration_s", "1 <= value <= 60 s (thesis: 6 s)")
        if not (ok(self.max_hz) and 10 <= self.max_hz <= 1000):
            bad("max_hz", "10 <= value <= 1000 Hz (thesis: 1 kHz)")
        if not (ok(self.rate_hz_per_s) and self.rate_hz_per_s > 0):
            bad("rate_hz_per_s", "> 0 Hz/s (thesis: 500)")
        if not (ok(self.sample_period_s) and 1e-4 <= self.sample_period_s <= 1e-3 + 1e-12):
            bad("sample_period_s", "1e-4 .. 1e-3 s")
        if not (isinstance(self.orders, tuple) and self.orders and all(isinstance(o, int) and 1 <= o <= 12
                                                                         for o in self.orders)):
            bad("orders", "a tuple of model orders 1..12 (thesis: 2, 4, 6)")

    @property
    def samples(self) -> int:
        return int(round(self.duration_s / self.sample_period_s))


def sweep_voltage_v(config: SweepConfig = SweepConfig()) -> np.ndarray:
    """Push-pull voltage sequence of the sweep, one value per control period (as received: aliased)."""
    n = config.samples
    t = np.arange(n) * config.sample_period_s
    chirp_s = config.max_hz / config.rate_hz_per_s          # 2 s per 0 -> 1 kHz chirp
    tau = np.mod(t, chirp_s)
    phase = 2 * np.pi * 0.5 * config.rate_hz_per_s * tau**2  # integral of f = rate * tau
    return config.amplitude_v * np.sin(phase)
