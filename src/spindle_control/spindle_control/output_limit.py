"""Output limiting: NaN guard, voltage clamp, slew limit - the last thing before the actuators.

Clamp +-``voltage_limit_v`` (150 V: the actuators' rated range, section 6.3) and at most
``slew_limit_v_per_s`` x period per sample (default 100 V per 1 ms); a NaN becomes 0 V.  Why these
values: docs/controller/safety.md.  Both are live parameters (``ControllerConfig``).
"""
from __future__ import annotations

from .controller_config import ControllerConfig

__all__ = ["OutputLimiter"]


class OutputLimiter:
    """Clamp and slew limit on the push-pull voltage u (V_D = +u, V_B = -u)."""

    def __init__(self, config: ControllerConfig):
        self.u_prev = 0.0              # the last voltage applied (the slew limit's start)
        self.saturation_count = 0
        self.configure(config)

    def configure(self, config: ControllerConfig) -> None:
        self.limit_v = config.voltage_limit_v
        self.slew_v = config.slew_limit_v_per_s * config.control_period_s

    def limit(self, u: float) -> tuple[float, bool]:
        """(u applied, saturated); the applied value is the next sample's slew start."""
        sat = False
        if u != u:
            u = 0.0
            sat = True
        lim = self.limit_v
        if u > lim:
            u, sat = lim, True
        elif u < -lim:
            u, sat = -lim, True
        du = u - self.u_prev
        s = self.slew_v
        if du > s:
            u, sat = self.u_prev + s, True
        elif du < -s:
            u, sat = self.u_prev - s, True
        self.u_prev = u
        if sat:
            self.saturation_count += 1
        return u, sat
