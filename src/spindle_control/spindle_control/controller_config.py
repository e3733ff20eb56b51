"""``ControllerConfig``: the controller's tuning and safety parameters, validated at construction.

The choices that matter (the reasons: docs/controller/safety.md): voltage clamp +-150 V (the
actuators' rated range, section 6.3); slew limit 1e5 V/s = 100 V per 1 ms period; watchdog 5
periods; a stream fault re-arms after 300 good samples (0 = latched).  Tuning defaults: the
learning does the periodic work, so the LQG is soft (alpha = 0.01, rho = 100); learning_gain 0.1
removes ~10 % of the periodic error per revolution.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from planer_tools.machine_facts import ACTUATOR_LIMIT_V, ENCODER_COUNTS_PER_REV, SENSOR_ANGLE_RAD

from .reference import CUTTERHEAD_RATIO, MAX_CLIPPED_FRACTION

__all__ = ["ControllerConfig", "ControllerConfigError", "LIVE_PARAMETERS", "finite_number"]

# Changeable while the loop runs (prepare_live_change / apply_live_change); everything else needs a restart.
LIVE_PARAMETERS = ("voltage_limit_v", "slew_limit_v_per_s", "learning_gain")


class ControllerConfigError(ValueError):
    """Invalid ``ControllerConfig`` field: names the field, the value and what is expected."""

    def __init__(self, what: str, value, expected: str):
        self.what, self.value, self.expected = what, value, expected
        super().__init__(f"ControllerConfig.{what} = {value!r}: expected {expected}")


def finite_number(x) -> bool:
    """A real number (not a bool), finite."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class ControllerConfig:
    """Tuning and safety parameters (validated; frozen).

    alpha, beta: Q = alpha I, R = beta I (section 7.3.3).  rho, gamma: V = rho F^T F,
    Z = gamma C C^T.  kr: reference feedforward gain (None = 1 / static gain of the model).
    lag_advance_s: reference advance on the K_r path and of the feedforward (section 8.2; None = the
    model's measured lag, time to 50 % of its step response).
    feedforward: thesis vibration feedforward, eq. 7.23-7.25.  learning: harmonic repetitive term.
    reach_fraction: the share of the voltage range the run-out reference may use (``reach_um``);
    max_clipped_fraction: refuse a reference whose placement within the reach would leave more than
    this share of its TIR uncorrected (``reference.place_within_reach``).
    """

    alpha: float = 0.01
    beta: float = 1.0
    rho: float = 100.0
    gamma: float = 1.0
    kr: float | None = None
    integral_action: bool = True
    current_estimator: bool = True
    lag_advance_s: float | None = None
    feedforward: bool = False
    learning: bool = True
    learning_gain: float = 0.1
    learning_leak: float = 1e-5
    learning_nyquist_fraction: float = 0.95
    blind_nyquist_fraction: float = 1.0  # no inter-sample model: harmonics up to this fraction (at least 2; 1 = off)
    inter_sample_correction: bool = True
    knife_trim_gain: float = 1.0         # knife-point trim, confirmed batches (reference_schedule); 0 = off
    max_harmonics: int = 60
    voltage_limit_v: float = ACTUATOR_LIMIT_V
    slew_limit_v_per_s: float = 1.0e5
    watchdog_periods: int = 5
    rearm_after_samples: int = 300
    control_period_s: float = 1e-3
    cutterhead_ratio: float = CUTTERHEAD_RATIO
    sensor_angle_rad: float = SENSOR_ANGLE_RAD
    knife_count: int = 4
    counts_per_rev: int = ENCODER_COUNTS_PER_REV
    reach_fraction: float = 0.9
    max_clipped_fraction: float = MAX_CLIPPED_FRACTION
    rpm_tolerance_pct: float = 0.5
    estimator_time_revs: float = 10.0
    horizon_samples: int = 300

    @property
    def stall_periods(self) -> int:
        """Periods without a sample before the input counts as stopped: ``watchdog_periods``, or the
        command horizon if longer (the driver applies the horizon meanwhile and falls to 0 V itself
        after it, so an earlier fault would add no safety, only the re-arm's 0 V)."""
        return max(self.watchdog_periods, self.horizon_samples)

    def __post_init__(self):
        pos = lambda name: finite_number(getattr(self, name)) and getattr(self, name) > 0  # noqa: E731
        for name in ("alpha", "beta", "rho", "gamma"):
            if not pos(name):
                raise ControllerConfigError(name, getattr(self, name), "a finite number > 0 (section 7.3.3)")
        if self.kr is not None and not finite_number(self.kr):
            raise ControllerConfigError("kr", self.kr, "a finite number or None (1 / static gain)")
        lag = self.lag_advance_s
        if lag is not None and not (finite_number(lag) and 0 <= lag <= 0.02):
            raise ControllerConfigError("lag_advance_s", self.lag_advance_s, "0 <= value <= 0.02 s or None (measured)")
        for name in ("integral_action", "current_estimator", "feedforward", "learning", "inter_sample_correction"):
            if not isinstance(getattr(self, name), bool):
                raise ControllerConfigError(name, getattr(self, name), "a bool")
        if not (finite_number(self.learning_gain) and 0 < self.learning_gain <= 2.0):
            raise ControllerConfigError("learning_gain", self.learning_gain,
                                        "0 < value <= 2 (fraction of the periodic error removed per revolution)")
        if not (finite_number(self.learning_leak) and 0 <= self.learning_leak < 0.1):
            raise ControllerConfigError("learning_leak", self.learning_leak, "0 <= value < 0.1")
        if not (finite_number(self.knife_trim_gain) and 0 <= self.knife_trim_gain <= 1):
            raise ControllerConfigError("knife_trim_gain", self.knife_trim_gain,
                                        "0 <= value <= 1 (fraction of a significant knife-point error trimmed)")
        if not (finite_number(self.learning_nyquist_fraction) and 0 < self.learning_nyquist_fraction <= 1):
            raise ControllerConfigError("learning_nyquist_fraction", self.learning_nyquist_fraction, "0 < value <= 1")
        if not (finite_number(self.blind_nyquist_fraction) and 0 < self.blind_nyquist_fraction <= 1):
            raise ControllerConfigError("blind_nyquist_fraction", self.blind_nyquist_fraction, "0 < value <= 1")
        if not (isinstance(self.max_harmonics, int) and 0 <= self.max_harmonics <= 200):
            raise ControllerConfigError("max_harmonics", self.max_harmonics, "an integer 0..200")
        if not (finite_number(self.voltage_limit_v) and 0 < self.voltage_limit_v <= 150):
            raise ControllerConfigError("voltage_limit_v", self.voltage_limit_v,
                                        "0 < value <= 150 V (actuator rating, section 6.3)")
        if not (finite_number(self.slew_limit_v_per_s) and 1e3 <= self.slew_limit_v_per_s <= 1e7):
            raise ControllerConfigError("slew_limit_v_per_s", self.slew_limit_v_per_s, "1e3 <= value <= 1e7 V/s")
        if not (isinstance(self.watchdog_periods, int) and not isinstance(self.watchdog_periods, bool)
                and 1 <= self.watchdog_periods <= 100):
            raise ControllerConfigError("watchdog_periods", self.watchdog_periods, "an integer 1..100")
        if not (isinstance(self.rearm_after_samples, int) and not isinstance(self.rearm_after_samples, bool)
                and 0 <= self.rearm_after_samples <= 10_000_000):
            raise ControllerConfigError("rearm_after_samples", self.rearm_after_samples,
                                        "an integer 0..10000000 (0 = a stream fault stays latched)")
        if not (finite_number(self.control_period_s) and 1e-4 <= self.control_period_s <= 1e-2):
            raise ControllerConfigError("control_period_s", self.control_period_s, "1e-4 <= value <= 1e-2 s")
        if not (finite_number(self.cutterhead_ratio) and 0.5 <= self.cutterhead_ratio <= 3):
            raise ControllerConfigError("cutterhead_ratio", self.cutterhead_ratio, "0.5..3 (Table 6.1: 1.26)")
        if not finite_number(self.sensor_angle_rad):
            raise ControllerConfigError("sensor_angle_rad", self.sensor_angle_rad, "a finite angle (pi/4)")
        if not (isinstance(self.knife_count, int) and 1 <= self.knife_count <= 64):
            raise ControllerConfigError("knife_count", self.knife_count, "an integer 1..64")
        if not (isinstance(self.counts_per_rev, int) and self.counts_per_rev >= 4):
            raise ControllerConfigError("counts_per_rev", self.counts_per_rev, "an integer >= 4 (2000)")
        if not (finite_number(self.reach_fraction) and 0 < self.reach_fraction <= 1):
            raise ControllerConfigError("reach_fraction", self.reach_fraction, "0 < value <= 1")
        if not (finite_number(self.max_clipped_fraction) and 0 <= self.max_clipped_fraction <= 1):
            raise ControllerConfigError("max_clipped_fraction", self.max_clipped_fraction, "0..1 (share of the TIR)")
        if not (finite_number(self.rpm_tolerance_pct) and 0 < self.rpm_tolerance_pct <= 20):
            raise ControllerConfigError("rpm_tolerance_pct", self.rpm_tolerance_pct, "0 < value <= 20 %")
        if not (isinstance(self.horizon_samples, int) and not isinstance(self.horizon_samples, bool)
                and 0 <= self.horizon_samples <= 1000):
            raise ControllerConfigError("horizon_samples", self.horizon_samples,
                                        "an integer 0..1000 (samples predicted with each command; 0 = none)")
        if not (finite_number(self.estimator_time_revs) and 1 <= self.estimator_time_revs <= 1000):
            raise ControllerConfigError("estimator_time_revs", self.estimator_time_revs, "1..1000 revolutions")

