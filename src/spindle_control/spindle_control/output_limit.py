"""Output limiting: NaN guard, voltage clamp, slew limit - the last thing before the actuators.

Clamp +-``voltage_limit_v`` (150 V: the actuators' rated range, section 6.3) and at most
``slew_limit_v_per_s`` x period per sample (default 100 V per 1 ms); a NaN becomes 0 V.  Why these
values: docs/controller/safety.md.  Both are live parameters (``ControllerConfig``).

``ramp_to_zero``: the answer of a controller that does not command (a lifecycle node not active): 0 V
reached from the last voltage through the slew limit, with the rest of the ramp (then 0 V) as the command
horizon, so a driver applying the horizon never steps.
"""
from __future__ import annotations

import math

from .controller_config import ControllerConfig

__all__ = ["OutputLimiter", "ramp_to_zero"]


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


def ramp_to_zero(u_v: float, step_v: float, horizon_samples: int) -> tuple[float, list]:
    """One slew-limited step of ``u_v`` toward 0 V, and the ramp's next ``horizon_samples`` voltages.

    Parameters
    ----------
    u_v : float
        The last voltage answered [V].
    step_v : float
        The slew limit per sample [V] (slew_limit_v_per_s x control period), > 0.
    horizon_samples : int
        How many further voltages to predict (>= 0).

    Returns
    -------
    (float, list of float)
        The voltage for this sample and the horizon after it (ending at 0 V once reached).
    """
    if not (step_v > 0 and math.isfinite(step_v)):
        raise ValueError(f"ramp_to_zero: step_v = {step_v!r}: expected a finite slew step > 0 V")
    if not math.isfinite(u_v):
        u_v = 0.0
    toward = lambda u: 0.0 if abs(u) <= step_v else u - math.copysign(step_v, u)  # noqa: E731
    u = toward(u_v)
    horizon, v = [], u
    for _ in range(int(horizon_samples)):
        v = toward(v)
        horizon.append(v)
    return u, horizon
