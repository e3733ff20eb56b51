"""``SpindleController``: reference + LQG + disturbance cancellation + safety, hardware-free.

The ROS node wraps this object; nothing here imports rclpy.  One call per control period:

    vb, vd, saturated = ctl.on_sample(sample_index, encoder_count, index_seen, eddy_a_um, eddy_b_um, rpm, now_s)

Signal chain of one sample (front-bearing frame, vertical axis B-D, + up):
    probes (a, b) --eq. 6.1--> y [um]                  encoder count --index--> theta [rad]
    reference (cutterhead, eq. 7.1-7.6) / 1.26, placed within +-reach_um() (common offset, clipping;
        reference.place_within_reach) --> r(theta)  (band-limited target s(theta) with learning)
    u = -K_x x_e - K_i i + K_r r_adv      (LQG tracking with integral action, eq. 7.22b)
        + u_L(theta)                       (harmonic learning / internal model, disturbance.py)
        - u_d(theta)                       (thesis feedforward, eq. 7.25, optional)
    safety: NaN guard, clamp +-150 V, slew limit --> u_applied;  V_D = +u, V_B = -u (push-pull)

Between the samples (beyond the thesis): at 1 kHz a knife at 5000 rpm moves 30 deg per sample and
the zero-order hold excites images of every harmonic above the Nyquist frequency, so "zero error
at the samples" is not "zero error where the knife cuts".  With the grey-box inter-sample model of
the identification (``InterSampleModel``) the learning works on the *baseband* output (the probe
reading minus the folded hold images, an FIR on the applied voltage) and the band-limited target
is placed so that the continuous output passes through e_i / 1.26 at each knife's real instant,
given where the knives fall between the samples (re-solved at revolution boundaries, cheap) and
the imbalance estimate (whose smooth vibration the hold does not shape).  Without that model the
target is met at the samples only.

Tuning defaults: the learning does the periodic work, so the LQG is soft (alpha = 0.01,
rho = 100: little sensor noise fed into the spindle); learning_gain 0.1 removes ~10 % of the
periodic error per revolution, the per-sample step is checked for stability on the model with the
plant gain at 0.7x/1.4x and halved until stable.

Modes: ``idle`` (no model: 0 V), ``identifying`` (sine sweep, then 0 V until
``finish_identification``), ``tracking`` (control on; with a zero reference this is vibration
control), ``fault`` (0 V; a stream fault re-arms by itself after ``rearm_after_samples`` good
samples, see below; any other fault is latched until ``reset_fault``).

Safety choices (documented here once):
* Voltage clamp +-150 V: the actuators' rated range (section 6.3, "0 to 150 V" per actuator; the
  push-pull pair takes +-150 V as in the plant model).
* Slew limit, default 1e5 V/s = 100 V per 1 ms period.  The thesis steps the actuators by up to
  80 V (Figure 6.8) and reports a ~1 ms response independent of the step size; the amplifier
  (1424 Hz, section 6.5.3) follows 100 V in one period.  100 V/period keeps the largest commanded
  force step at 14 N/um x 0.152 um/V x 100 V ~ 210 N, inside the 30-1000 N cutting impulses the
  spindle is built for (section 2.1.1), and lets a commanded full swing (-150 -> +150 V) take 3
  periods instead of 1.  It is a ``ControllerConfig`` parameter.
* Before the index pulse has been seen the absolute angle is unknown (section 7.5.3): no run-out
  tracking, no learning, no angle-based feedforward; the LQG regulates the spindle to 0 um
  (vibration feedback only).  A reference received meanwhile waits and is switched in at the first
  revolution boundary after the index.
* Invalid samples (NaN/inf probes, rpm, an encoder count out of range) are dropouts: the
  estimator only predicts, the integrator and the learning hold, the last good voltage logic
  continues.  ``watchdog_periods`` (5) consecutive dropouts, a gap of that many sample indices,
  or ``watchdog(now_s)`` seeing no sample for that long -> 0 V and fault.
* References are switched at a revolution boundary (encoder wrap), never mid-revolution; a
  refused reference leaves the last good one in use.
* Index acquisition: the controller trusts the absolute angle only after it has itself seen the
  index go by, i.e. a sample whose ``index_seen`` turned true after a false one, or an encoder
  wrap (count decreasing) between two valid samples it received that both had ``index_seen``.  A
  freshly started (restarted) controller whose driver saw the index long ago therefore regulates
  vibration only (0 um, no learning, no run-out) until the next wrap, at most one revolution.
* Stream faults re-arm (``rearm_after_samples``, default 300; 0 = latched until a restart or
  ``reset_fault``).  A watchdog trip, a gap, a run of invalid samples or the node's timeout are
  input faults, not controller faults: on this 2-core machine a single Python scheduling stall
  of the 1 kHz loop (2-20 per minute measured, ``bench/soak.py``) trips the 5-period watchdog,
  and latching would end closed-loop control for the run.  The output stays 0 V while the stream
  proves itself: ``rearm_after_samples`` consecutive valid samples, each index one more than the
  previous (stale/duplicate samples are answered with 0 V and neither count nor reset), and no
  watchdog stall meanwhile; any invalid sample, gap or stall restarts the count.  300 samples is
  3 revolutions at the plant's slowest speed (600 rpm) at 1 kHz and 60 watchdog windows: a dead
  probe or a cable that glitches every few hundred ms never re-arms, a one-off stall costs 0.3 s.
  On re-arm the loop states restart (LQG estimator and integrator, the learned transient of the
  harmonic learning, which keeps its model-based part), the output starts from 0 V through the
  slew limit, and the index must be re-acquired before run-out tracking (the reference waits,
  as before the first index).  Re-arms and the last fault's reason are in the status.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from .disturbance import HarmonicLearning, ImbalanceFeedforward, SynchronousEstimator, harmonic_count
from .identification import (IdentificationError, IdentificationResult, InterSampleModel, StateSpaceModel,
                             SweepConfig, identify, sweep_voltage_v)
from .lqg import LqgCompensator, LqgDesignError, LqgGains, closed_loop_matrices, design_lqg
from .reference import (BandLimitedTarget, CUTTERHEAD_RATIO, MAX_CLIPPED_FRACTION, ReachPlacement, ReferenceError,
                        ReferenceProfile, RunoutReference)

__all__ = ["ControllerConfig", "ControllerConfigError", "ControllerStatus", "SpindleController", "MODES",
           "LIVE_PARAMETERS", "LiveChange", "ReferenceError"]

MODES = ("idle", "identifying", "tracking", "fault")
# Changeable while the loop runs (prepare_live_change / apply_live_change); everything else needs a restart.
LIVE_PARAMETERS = ("voltage_limit_v", "slew_limit_v_per_s", "learning_gain")
TWO_PI = 2.0 * math.pi


class ControllerConfigError(ValueError):
    """Invalid ``ControllerConfig`` field: names the field, the value and what is expected."""

    def __init__(self, what: str, value, expected: str):
        self.what, self.value, self.expected = what, value, expected
        super().__init__(f"ControllerConfig.{what} = {value!r}: expected {expected}")


def _num(x) -> bool:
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
    inter_sample_correction: bool = True
    max_harmonics: int = 60
    voltage_limit_v: float = 150.0
    slew_limit_v_per_s: float = 1.0e5
    watchdog_periods: int = 5
    rearm_after_samples: int = 300
    control_period_s: float = 1e-3
    cutterhead_ratio: float = CUTTERHEAD_RATIO
    sensor_angle_rad: float = math.pi / 4
    knife_count: int = 4
    counts_per_rev: int = 2000
    reach_fraction: float = 0.9
    max_clipped_fraction: float = MAX_CLIPPED_FRACTION
    rpm_tolerance_pct: float = 0.5
    estimator_time_revs: float = 10.0

    def __post_init__(self):
        pos = lambda name: _num(getattr(self, name)) and getattr(self, name) > 0  # noqa: E731
        for name in ("alpha", "beta", "rho", "gamma"):
            if not pos(name):
                raise ControllerConfigError(name, getattr(self, name), "a finite number > 0 (section 7.3.3)")
        if self.kr is not None and not _num(self.kr):
            raise ControllerConfigError("kr", self.kr, "a finite number or None (1 / static gain)")
        if self.lag_advance_s is not None and not (_num(self.lag_advance_s) and 0 <= self.lag_advance_s <= 0.02):
            raise ControllerConfigError("lag_advance_s", self.lag_advance_s, "0 <= value <= 0.02 s or None (measured)")
        for name in ("integral_action", "current_estimator", "feedforward", "learning", "inter_sample_correction"):
            if not isinstance(getattr(self, name), bool):
                raise ControllerConfigError(name, getattr(self, name), "a bool")
        if not (_num(self.learning_gain) and 0 < self.learning_gain <= 2.0):
            raise ControllerConfigError("learning_gain", self.learning_gain,
                                        "0 < value <= 2 (fraction of the periodic error removed per revolution)")
        if not (_num(self.learning_leak) and 0 <= self.learning_leak < 0.1):
            raise ControllerConfigError("learning_leak", self.learning_leak, "0 <= value < 0.1")
        if not (_num(self.learning_nyquist_fraction) and 0 < self.learning_nyquist_fraction <= 1):
            raise ControllerConfigError("learning_nyquist_fraction", self.learning_nyquist_fraction, "0 < value <= 1")
        if not (isinstance(self.max_harmonics, int) and 0 <= self.max_harmonics <= 200):
            raise ControllerConfigError("max_harmonics", self.max_harmonics, "an integer 0..200")
        if not (_num(self.voltage_limit_v) and 0 < self.voltage_limit_v <= 150):
            raise ControllerConfigError("voltage_limit_v", self.voltage_limit_v,
                                        "0 < value <= 150 V (actuator rating, section 6.3)")
        if not (_num(self.slew_limit_v_per_s) and 1e3 <= self.slew_limit_v_per_s <= 1e7):
            raise ControllerConfigError("slew_limit_v_per_s", self.slew_limit_v_per_s, "1e3 <= value <= 1e7 V/s")
        if not (isinstance(self.watchdog_periods, int) and not isinstance(self.watchdog_periods, bool)
                and 1 <= self.watchdog_periods <= 100):
            raise ControllerConfigError("watchdog_periods", self.watchdog_periods, "an integer 1..100")
        if not (isinstance(self.rearm_after_samples, int) and not isinstance(self.rearm_after_samples, bool)
                and 0 <= self.rearm_after_samples <= 10_000_000):
            raise ControllerConfigError("rearm_after_samples", self.rearm_after_samples,
                                        "an integer 0..10000000 (0 = a stream fault stays latched)")
        if not (_num(self.control_period_s) and 1e-4 <= self.control_period_s <= 1e-2):
            raise ControllerConfigError("control_period_s", self.control_period_s, "1e-4 <= value <= 1e-2 s")
        if not (_num(self.cutterhead_ratio) and 0.5 <= self.cutterhead_ratio <= 3):
            raise ControllerConfigError("cutterhead_ratio", self.cutterhead_ratio, "0.5..3 (Table 6.1: 1.26)")
        if not _num(self.sensor_angle_rad):
            raise ControllerConfigError("sensor_angle_rad", self.sensor_angle_rad, "a finite angle (pi/4)")
        if not (isinstance(self.knife_count, int) and 1 <= self.knife_count <= 64):
            raise ControllerConfigError("knife_count", self.knife_count, "an integer 1..64")
        if not (isinstance(self.counts_per_rev, int) and self.counts_per_rev >= 4):
            raise ControllerConfigError("counts_per_rev", self.counts_per_rev, "an integer >= 4 (2000)")
        if not (_num(self.reach_fraction) and 0 < self.reach_fraction <= 1):
            raise ControllerConfigError("reach_fraction", self.reach_fraction, "0 < value <= 1")
        if not (_num(self.max_clipped_fraction) and 0 <= self.max_clipped_fraction <= 1):
            raise ControllerConfigError("max_clipped_fraction", self.max_clipped_fraction, "0..1 (share of the TIR)")
        if not (_num(self.rpm_tolerance_pct) and 0 < self.rpm_tolerance_pct <= 20):
            raise ControllerConfigError("rpm_tolerance_pct", self.rpm_tolerance_pct, "0 < value <= 20 %")
        if not (_num(self.estimator_time_revs) and 1 <= self.estimator_time_revs <= 1000):
            raise ControllerConfigError("estimator_time_revs", self.estimator_time_revs, "1..1000 revolutions")


@dataclass(frozen=True)
class ControllerStatus:
    """Snapshot for planer_msgs/ControllerStatus (plus diagnostics).

    rearms: stream faults left by the re-arm policy.  last_fault_reason: the latest fault's reason,
    kept after a re-arm (``fault_reason`` is empty outside ``fault``).  index_acquired_sample: the
    sample index at which this controller last acquired the index (-1 = not acquired since start or
    re-arm).  tracking_samples: samples answered in ``tracking`` mode.
    """

    mode: str
    rms_tracking_error_um: float
    vibration_amplitude_um: float
    imbalance_amplitude_um: float
    imbalance_angle_rad: float
    model_revision: int
    gain_revision: int
    reference_revision: int
    samples_processed: int
    saturation_count: int
    rejected_references: int
    watchdog_trips: int
    dropouts: int
    fault_reason: str
    index_seen: bool
    rpm: float
    harmonics: int
    identification_pending: bool
    last_voltage_v: float
    reference_offset_um: float = 0.0          # common offset of the knives' targets, cutterhead, + = up
    reference_clipped_um: tuple = ()          # per knife, cutterhead: what the reach clipped off
    reference_residual_tir_um: float = 0.0    # TIR left by the placed reference, cutterhead
    rearms: int = 0
    last_fault_reason: str = ""
    index_acquired_sample: int = -1
    tracking_samples: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class LiveChange:
    """A validated run-time change of ``LIVE_PARAMETERS`` (``SpindleController.prepare_live_change``)."""

    changes: dict
    config: ControllerConfig
    speed: "_SpeedDesign | None"     # re-designed learning step (learning_gain changed), computed off the loop
    gain_revision: int               # the design ``speed`` was computed for


class _SpeedDesign:
    """Everything that depends on the gains *and* the spindle speed."""

    def __init__(self, gains: LqgGains, cfg: ControllerConfig, rpm: float, lag_s: float,
                 inter_sample: InterSampleModel | None = None, alias_taps: np.ndarray | None = None):
        self.rpm = float(rpm)
        self.omega_rad_s = TWO_PI * rpm / 60.0
        ts = cfg.control_period_s
        self.harmonics = harmonic_count(rpm, ts, cfg.max_harmonics, cfg.learning_nyquist_fraction)
        big_a, _, b_v, c_cl, c_u = closed_loop_matrices(gains)
        eye = np.eye(big_a.shape[0])
        t = np.zeros(self.harmonics, dtype=complex)
        m_taps = np.arange(1, (alias_taps.size if alias_taps is not None else 0) + 1)
        for k in range(self.harmonics):
            z = np.exp(1j * (k + 1) * self.omega_rad_s * ts)
            x = np.linalg.solve(z * eye - big_a, b_v)
            t[k] = complex((c_cl @ x)[0, 0])
            if alias_taps is not None:       # learning sees the baseband output y - alias(u)
                tu = complex((c_u @ x)[0, 0]) + 1.0
                t[k] -= complex(np.sum(alias_taps * z ** (-m_taps.astype(float)))) * tu
        self.closed_loop_response = t
        self.advance_rad = self.omega_rad_s * lag_s
        # learning step per sample: the per-revolution gain spread over the samples of a revolution,
        # halved until the learning loop is stable on the model with the plant gain at 0.7x and 1.4x
        n_rev = 60.0 / rpm / ts
        mu = min(0.1, cfg.learning_gain / max(n_rev, 1.0))
        self.learning_stable = True
        if self.harmonics and cfg.learning:
            for _ in range(12):
                if all(learning_spectral_radius(gains, self.omega_rad_s * ts, t, mu, g, alias_taps) < 1.0 - 1e-4
                       for g in (1.0, 0.7, 1.4)):
                    break
                mu *= 0.5
            else:
                self.learning_stable = False
        self.learning_step = mu
        self.kernel_taus_s = None
        self.kernel = None
        if inter_sample is not None and self.harmonics > 0:
            self.kernel_taus_s, self.kernel = inter_sample.kernel_table(self.omega_rad_s, self.harmonics)

    def kernel_rows(self, taus_s: np.ndarray) -> np.ndarray:
        """Inter-sample kernel at each knife's offset from its preceding sample (linear interpolation)."""
        grid, k = self.kernel_taus_s, self.kernel
        x = np.clip(taus_s / grid[-1] * (grid.size - 1), 0, grid.size - 1 - 1e-9)
        i = x.astype(int)
        f = (x - i)[:, None]
        return k[i] * (1 - f) + k[i + 1] * f


class SpindleController:
    """Hardware-free controller core (see module docstring)."""

    def __init__(self, config: ControllerConfig | None = None, model: StateSpaceModel | None = None,
                 inter_sample: InterSampleModel | None = None):
        cfg = config if config is not None else ControllerConfig()
        if not isinstance(cfg, ControllerConfig):
            raise ControllerConfigError("config", cfg, "a ControllerConfig")
        self.config = cfg
        self._ts = cfg.control_period_s
        self._sin_phi, self._cos_phi = math.sin(cfg.sensor_angle_rad), math.cos(cfg.sensor_angle_rad)
        self._slew_v = cfg.slew_limit_v_per_s * cfg.control_period_s
        self._vlim = cfg.voltage_limit_v
        self._count_scale = TWO_PI / cfg.counts_per_rev
        self.model: StateSpaceModel | None = None
        self.inter_sample: InterSampleModel | None = None
        self.gains: LqgGains | None = None
        self._comp: LqgCompensator | None = None
        self._speed: _SpeedDesign | None = None
        self._learning: HarmonicLearning | None = None
        self.model_revision = 0
        self.gain_revision = 0
        self._lag_s = 0.0
        # reference
        self._ref: RunoutReference | None = None
        self._pending: RunoutReference | None = None
        self._profile: ReferenceProfile | None = None
        self._target = np.zeros(1, dtype=complex)
        self._target_solver: BandLimitedTarget | None = None
        self._knife_taus = None
        self._target_d1 = 0j
        self._target_a = np.zeros(0)
        self._target_b = np.zeros(0)
        self.rejected_references = 0
        self._last_rejection = ""
        # feedforward (eq. 7.23-7.25)
        self._ff_manual: tuple | None = None
        self._ff: ImbalanceFeedforward | None = None
        # counters / safety
        self.samples_processed = 0
        self.saturation_count = 0
        self.watchdog_trips = 0
        self.dropouts = 0
        self._consecutive_dropouts = 0
        self._mode = "idle"
        self._fault_reason = ""
        self._last_fault_reason = ""
        self._fault_rearmable = False
        self._good_in_fault = 0          # consecutive good samples since the fault (re-arm policy)
        self.rearms = 0
        self.tracking_samples = 0
        self._last_index: int | None = None
        self._last_time_s: float | None = None
        self._last_count = -1
        self._prev_idx: bool | None = None   # driver's index_seen on the previous valid sample (None: none yet)
        self._index_seen = False              # this controller has acquired the index (absolute angle)
        self._index_acquired_sample = -1
        self._rpm = 0.0
        self._u_prev = 0.0
        self._last_cmd = (0.0, 0.0, False)
        # identification
        self._sweep: np.ndarray | None = None
        self._sweep_cfg: SweepConfig | None = None
        self._sweep_k = 0
        self._sweep_y: list = []
        self._sweep_u: list = []
        self._sweep_rpm = 0.0
        self._ident_pending = False
        self._ident_prev_mode = "idle"
        self.last_identification: IdentificationResult | None = None
        self._ident_message = ""
        # estimators
        self._imb = SynchronousEstimator(1)
        self._resid = SynchronousEstimator(1)
        self._x_ol = np.zeros(0)
        self._x_tmp = np.zeros(0)
        self._err_buf = np.zeros(0)
        self._err_i = 0
        self._err_n = 0
        if model is not None:
            self.set_model(model, inter_sample)

    # ------------------------------------------------------------------ design
    def set_model(self, model: StateSpaceModel, inter_sample: InterSampleModel | None = None,
                  **gain_overrides) -> None:
        """Install a plant model (identification or knowledge base) and re-design.

        ``inter_sample``: optional grey-box model of the response between samples (identification).
        """
        if not isinstance(model, StateSpaceModel):
            raise LqgDesignError(f"set_model: expected a StateSpaceModel, got {type(model).__name__}")
        if abs(model.sample_period_s - self._ts) > 1e-12:
            raise LqgDesignError(f"model sampled at {model.sample_period_s} s, controller runs at {self._ts} s")
        cfg = replace(self.config, **gain_overrides) if gain_overrides else self.config
        gains = self._design(model, cfg)       # raises before anything changes
        self.config = cfg
        self.model = model
        self.inter_sample = inter_sample if isinstance(inter_sample, InterSampleModel) else None
        self.model_revision += 1
        self._install(gains)

    def set_gains(self, **overrides) -> None:
        """Re-design with new tuning (alpha, beta, rho, gamma, kr, ...) on the current model."""
        if self.model is None:
            raise LqgDesignError("set_gains: no plant model yet (identify first)")
        cfg = replace(self.config, **overrides)
        gains = self._design(self.model, cfg)
        self.config = cfg
        self._install(gains)

    def _design(self, model: StateSpaceModel, cfg: ControllerConfig) -> LqgGains:
        return design_lqg(model, cfg.alpha, cfg.beta, cfg.rho, cfg.gamma, cfg.kr, cfg.integral_action,
                          cfg.current_estimator)

    def _install(self, gains: LqgGains) -> None:
        self.gains = gains
        self.gain_revision += 1
        self._comp = LqgCompensator(gains)
        m = gains.model
        self._lag_s = self.config.lag_advance_s if self.config.lag_advance_s is not None else measured_lag_s(m)
        self._x_ol = np.zeros(m.order)
        self._x_tmp = np.zeros(m.order)
        grey = self.inter_sample if self.config.inter_sample_correction else None
        self._alias_taps = grey.alias_fir() if grey is not None else None
        nt = self._alias_taps.size if self._alias_taps is not None else 0
        self._alias_rev = np.ascontiguousarray(self._alias_taps[::-1]) if nt else np.zeros(0)
        self._u_hist = np.zeros(2 * nt)
        self._u_pos = 0
        self._a_ol = np.ascontiguousarray(m.a)
        self._b_ol = np.ascontiguousarray(m.b.ravel())
        self._c_ol = np.ascontiguousarray(m.c.ravel())
        self._speed = None
        self._learning = None
        if self._rpm > 0:
            self._speed_update(self._rpm)
        self._rebuild_ff()
        if self._mode in ("idle",):
            self._mode = "tracking"

    @property
    def lag_s(self) -> float:
        return self._lag_s

    def prepare_speed(self, rpm: float) -> None:
        """Precompute the speed-dependent design (learning harmonics, stability check, inter-sample
        kernel; a few to ~50 ms) before the samples arrive, so that the first sample is cheap.
        Otherwise it happens in the first ``on_sample`` and whenever the speed moves by more than
        ``rpm_tolerance_pct``."""
        if not (_num(rpm) and rpm > 0):
            raise ValueError(f"prepare_speed: rpm = {rpm!r}: expected a finite speed > 0")
        self._rpm = float(rpm)
        if self.gains is not None:
            self._speed_update(self._rpm)

    def prepare_live_change(self, **changes) -> LiveChange:
        """Validate a run-time change of ``LIVE_PARAMETERS`` without touching the running loop.

        Raises ``ControllerConfigError`` (field, value, expected) for an unknown name or a value out of
        range (e.g. voltage_limit_v beyond 150 V); the expensive part of a learning_gain change (the
        learning step's stability check, section 7.4) is done here, so ``apply_live_change`` is cheap.
        """
        cfg = self.check_live_change(**changes)
        speed = None
        cur = self._speed
        if "learning_gain" in changes and cur is not None and self.gains is not None:
            speed = _SpeedDesign(self.gains, cfg, cur.rpm, self._lag_s, None, self._alias_taps)
            speed.kernel_taus_s, speed.kernel = cur.kernel_taus_s, cur.kernel   # unchanged by the gain
        return LiveChange(dict(changes), cfg, speed, self.gain_revision)

    def check_live_change(self, **changes) -> ControllerConfig:
        """Validation only (cheap): the config the change would give, or ``ControllerConfigError``."""
        for name, value in changes.items():
            if name not in LIVE_PARAMETERS:
                raise ControllerConfigError(name, value, f"one of {LIVE_PARAMETERS} at run time "
                                                         "(the others are read at start: restart the controller)")
        return replace(self.config, **changes)            # __post_init__ validates

    def apply_live_change(self, change: LiveChange) -> None:
        """Install a prepared change (call between samples; takes effect at the next sample)."""
        if not isinstance(change, LiveChange):
            raise ControllerConfigError("change", change, "a LiveChange from prepare_live_change")
        self.config = replace(self.config, **change.changes)
        self._vlim = self.config.voltage_limit_v
        self._slew_v = self.config.slew_limit_v_per_s * self._ts
        if "learning_gain" in change.changes and self._speed is not None:
            sp = change.speed
            if sp is None or sp.rpm != self._speed.rpm or change.gain_revision != self.gain_revision \
                    or self._learning is None:
                self._speed_update(self._rpm)            # speed or gains moved meanwhile: full re-design
            else:
                self._speed = sp
                self._learning.set_gain(sp.learning_step)

    def _speed_update(self, rpm: float) -> None:
        old = self._learning
        grey = self.inter_sample if self.config.inter_sample_correction else None
        self._speed = sp = _SpeedDesign(self.gains, self.config, rpm, self._lag_s, grey, self._alias_taps)
        self._learning = HarmonicLearning(sp.closed_loop_response, sp.learning_step, self.config.learning_leak)
        if old is not None and old.harmonics and self._learning.harmonics:
            k = min(old.harmonics, self._learning.harmonics)
            # keep what was learned (mostly the imbalance, which scales with speed^2: restart from it)
            c = np.zeros(self._learning.harmonics, dtype=complex)
            c[:k] = (old.coefficients - (old.a0 + 1j * old.b0))[:k]
            self._learning.a[:] = c.real
            self._learning.b[:] = c.imag
        n_rev = max(1, int(round(60.0 / rpm / self._ts)))
        self._err_buf = np.zeros(n_rev)
        self._err_i = 0
        self._err_n = 0
        tau = self.config.estimator_time_revs * n_rev
        self._imb = SynchronousEstimator(1, tau)
        self._resid = SynchronousEstimator(1, tau)
        self._rebuild_profile()
        self._rebuild_ff()

    def _rebuild_profile(self) -> None:
        sp, lr = self._speed, self._learning
        self._target_solver = None
        self._knife_taus = None
        if self._ref is None or sp is None:
            self._profile = None
            self._target = np.zeros((lr.harmonics if lr else 0) + 1, dtype=complex)
        else:
            cfg = self.config
            # the pulses within the actuators' two-sided reach: common offset, then clipping (reference.py)
            self._profile = ReferenceProfile(self._ref, sp.rpm, cfg.counts_per_rev, cfg.cutterhead_ratio,
                                             reach_um=self.reach_um())
            h = lr.harmonics if lr is not None else 0
            if h > 0:
                self._target_solver = BandLimitedTarget(self._profile, h)
                self._target = self._target_solver.solve()
                self._knife_phasor1 = np.exp(1j * self._profile.knife_angles_rad)
            else:
                self._target = np.array([np.mean(self._profile.table_um)], dtype=complex)
        self._set_target(self._target)

    def _retarget(self, theta: float) -> None:
        """At a revolution boundary: place the knife constraints where the knives really are relative
        to the sampling instants (inter-sample kernel), if that changed since the last revolution."""
        sp, solver = self._speed, self._target_solver
        if solver is None or sp is None or sp.kernel is None:
            return
        ts = self._ts
        dt = np.mod(self._profile.knife_angles_rad - theta, TWO_PI) / sp.omega_rad_s
        taus = dt - np.floor(dt / ts) * ts
        d1 = complex(self._imb.phasors[0]) if self._imb.samples > 0 else 0j
        moved = self._knife_taus is None or np.max(np.abs(taus - self._knife_taus)) >= 2e-6
        if not moved and abs(d1 - self._target_d1) <= 0.01 * abs(d1) + 0.002:
            return                                   # nothing moved: keep the target (cheap path)
        if moved:                                    # the knives moved relative to the samples: refactor
            self._knife_taus = taus
            self._kernel_now = sp.kernel_rows(taus)
            self._prepared = solver.prepare(self._kernel_now)
        self._target_d1 = d1
        kern = self._kernel_now
        # the imbalance's smooth vibration D is not shaped by the hold: y(C) = sum Re(S K) + Re(D e^{i th}(1 - K_1))
        shift = np.real(d1 * self._knife_phasor1 * (kern[:, 0] - 1.0))
        self._set_target(solver.solve(rhs_shift_um=shift, prepared=self._prepared))

    def _set_target(self, target: np.ndarray) -> None:
        sp, lr = self._speed, self._learning
        self._target = target
        self._target_a = np.ascontiguousarray(self._target[1:].real)
        self._target_b = np.ascontiguousarray(self._target[1:].imag)
        if lr is not None and lr.harmonics:
            t = sp.closed_loop_response
            c0 = np.where(np.abs(t) > 1e-9, self._target[1:] / np.where(np.abs(t) > 1e-9, t, 1.0), 0.0)
            lr.set_baseline(c0, shift_learned=True)

    def _rebuild_ff(self) -> None:
        self._ff = None
        if not self.config.feedforward or self.model is None:
            return
        g = self.model.dc_gain_um_per_v()
        if self._ff_manual is not None:
            self._ff = ImbalanceFeedforward(self._ff_manual[0], self._ff_manual[1], g, self._lag_s)

    def set_vibration_feedforward(self, amplitude_um: float, angle_rad: float) -> None:
        """Predetermined vibration X [um, front bearing] and imbalance angle theta_a (eq. 7.23)."""
        if not (_num(amplitude_um) and amplitude_um >= 0 and _num(angle_rad)):
            raise ValueError(f"set_vibration_feedforward: amplitude {amplitude_um!r} um / angle {angle_rad!r} rad "
                             "must be finite, amplitude >= 0")
        self._ff_manual = (float(amplitude_um), float(angle_rad))
        self._rebuild_ff()

    def use_online_imbalance_for_feedforward(self) -> tuple:
        """Take X, theta_a from the online imbalance estimate (uncontrolled-equivalent vibration)."""
        x, a = self._imb.amplitude(), self._imb.angle_rad()
        self.set_vibration_feedforward(x, a)
        return x, a

    # ------------------------------------------------------------------ reference
    def set_reference(self, reference: RunoutReference) -> None:
        """Validate and queue a run-out reference; it is switched in at the next revolution boundary.

        Raises ``ReferenceError`` (a ValueError) with ``.reason``; the last good reference stays.
        """
        try:
            if not isinstance(reference, RunoutReference):
                raise ReferenceError(f"expected a RunoutReference, got {type(reference).__name__}")
            reach = self.reach_um()
            reference.validate(self.config.knife_count, self.config.counts_per_rev,
                               self._rpm if self._rpm > 0 else None, reach, self.config.cutterhead_ratio,
                               self.config.max_clipped_fraction)
        except ReferenceError as err:
            self.rejected_references += 1
            self._last_rejection = f"reference refused: {err.reason}"
            raise
        self._last_rejection = ""
        self._pending = reference

    def refuse_reference(self, reason: str) -> None:
        """Count a reference refused before it reached ``set_reference`` (wrong publisher, unknown
        shape): it shows in ``status().rejected_references`` / ``fault_reason`` like any other."""
        self.rejected_references += 1
        self._last_rejection = f"reference refused: {reason}"

    def clear_reference(self) -> None:
        """Zero reference (vibration control only) from the next revolution boundary."""
        self._pending = RunoutReference((0.0,) * self.config.knife_count,
                                        tuple(int(i * self.config.counts_per_rev / self.config.knife_count)
                                              for i in range(self.config.knife_count)), 0, "rectangular", 0.5, 0, 0,
                                        (self._ref.revision if self._ref else 0))

    @property
    def reference(self) -> RunoutReference | None:
        return self._ref

    @property
    def placement(self) -> ReachPlacement | None:
        """Where the reference in use was placed within the reach (offset, clipping), None without one."""
        return self._profile.placement if self._profile is not None else None

    def reach_um(self) -> float:
        """Front-bearing reach [um]: reach_fraction x voltage limit x static gain."""
        g = abs(self.model.dc_gain_um_per_v()) if self.model is not None else 0.133  # Table 6.1 slope
        return self.config.reach_fraction * self._vlim * g

    # ------------------------------------------------------------------ identification
    def start_identification(self, sweep: SweepConfig | None = None) -> None:
        """Begin the sine sweep of section 6.5.3 (the controller drives the actuators)."""
        if self._mode == "fault":
            raise IdentificationError(f"identification refused: controller in fault ({self._fault_reason})")
        if self._mode == "identifying":
            raise IdentificationError("identification refused: already running")
        cfg = sweep if sweep is not None else SweepConfig(sample_period_s=self._ts)
        if abs(cfg.sample_period_s - self._ts) > 1e-12:
            raise IdentificationError(f"sweep sampled at {cfg.sample_period_s} s, controller runs at {self._ts} s")
        self._sweep_cfg = cfg
        self._sweep = sweep_voltage_v(cfg)
        self._sweep_k = 0
        self._sweep_u, self._sweep_y = [], []
        self._sweep_rpm = self._rpm
        self._ident_pending = False
        self._ident_prev_mode = self._mode
        self._ident_message = ""
        self._mode = "identifying"

    @property
    def identification_message(self) -> str:
        """How the latest identification ended ('' while none has ended since the last start)."""
        return self._ident_message

    @property
    def identification_pending(self) -> bool:
        """True when the sweep is recorded and ``finish_identification`` should be called."""
        return self._ident_pending

    def finish_identification(self) -> IdentificationResult:
        """N4SID + PEM on the recorded sweep, order choice, re-design (may take ~1 s; call off the loop)."""
        if not self._ident_pending:
            raise IdentificationError("no recorded sweep to identify (start_identification first, wait for the end)")
        u, y = np.array(self._sweep_u), np.array(self._sweep_y)
        rpm = self._sweep_rpm
        self._ident_pending = False
        try:
            res = identify(u, y, self._sweep_cfg, spindle_hz=rpm / 60.0 if rpm > 0 else None)
            self.set_model(res.model, res.inter_sample)
        except (IdentificationError, LqgDesignError) as err:
            self._mode = self._ident_prev_mode if self._ident_prev_mode != "identifying" else "idle"
            if self.gains is None:
                self._mode = "idle"
            self._ident_message = f"identification failed: {err}"
            raise
        self.last_identification = res
        self._mode = "tracking"
        self._reset_loop_state()
        self._last_index = None        # the computation may have taken many periods: restart the stream checks
        self._last_time_s = None
        return res

    def abort_identification(self, reason: str = "aborted") -> None:
        if self._mode == "identifying":
            self._mode = self._ident_prev_mode if (self._ident_prev_mode != "identifying" and self.gains) else \
                ("tracking" if self.gains else "idle")
            self._sweep = None
            self._ident_pending = False
            self._ident_message = f"identification aborted: {reason}"
            self._u_prev = 0.0

    # ------------------------------------------------------------------ safety
    def _fault(self, reason: str, rearmable: bool = True):
        """0 V now.  ``rearmable``: an input (stream) fault, left by the re-arm policy; otherwise
        latched until ``reset_fault``."""
        if self._mode != "fault":
            if self._mode == "identifying":
                self._sweep = None
                self._ident_pending = False
                self._ident_message = f"identification aborted: {reason}"
            self._mode = "fault"
            self._fault_reason = reason
            self._last_fault_reason = reason
            self._fault_rearmable = rearmable
            self._good_in_fault = 0
        elif not rearmable:
            self._fault_rearmable = False
        self._u_prev = 0.0
        self._last_cmd = (0.0, 0.0, False)
        return self._last_cmd

    def watchdog(self, now_s: float | None = None) -> bool:
        """Call periodically; True when the input has stopped (-> 0 V and fault) or a fault is latched."""
        now = time.monotonic() if now_s is None else float(now_s)
        limit = self.config.watchdog_periods * self._ts
        if self._mode == "fault":
            if self._last_time_s is not None and now - self._last_time_s > limit + 1e-9:
                self._good_in_fault = 0          # stalled again: the re-arm count starts over
            return True
        if self._last_time_s is None:
            return False
        if now - self._last_time_s > limit + 1e-9 and self._mode in ("tracking", "identifying"):
            self.watchdog_trips += 1
            self._fault(f"watchdog: no sample for {1e3 * (now - self._last_time_s):.1f} ms "
                        f"(> {self.config.watchdog_periods} periods)")
            return True
        return False

    def on_timeout(self):
        """The node's own timeout path: output 0 V now and latch a fault.  Returns the zero command."""
        if self._mode != "fault":
            self.watchdog_trips += 1
        return self._fault("timeout: sample stream stopped (node timeout)")

    def reset_fault(self) -> None:
        """Leave the fault state (any fault); loop states restart from zero (learning keeps its
        model-based part), the output from 0 V, and the index must be re-acquired before tracking."""
        if self._mode != "fault":
            return
        self._leave_fault()
        self._last_index = None
        self._last_time_s = None

    def _leave_fault(self) -> None:
        self._fault_reason = ""
        self._fault_rearmable = False
        self._good_in_fault = 0
        self._mode = "tracking" if self.gains is not None else "idle"
        self._consecutive_dropouts = 0
        self._reset_loop_state()
        self._forget_index()

    def _forget_index(self) -> None:
        """The absolute angle is no longer trusted: no run-out tracking until the index is re-acquired."""
        self._index_seen = False
        self._index_acquired_sample = -1
        self._prev_idx = None
        self._last_count = -1
        if self._pending is None:
            self._pending = self._ref
        if self._ref is not None:
            self._ref = None
            self._rebuild_profile()

    def _fault_sample(self, k: int | None, valid: bool) -> tuple:
        """A sample while in fault: 0 V; count it towards the re-arm (see module docstring)."""
        self.samples_processed += 1
        need = self.config.rearm_after_samples
        if self._fault_rearmable and need > 0:
            in_order = k is not None and (self._last_index is None or k == self._last_index + 1)
            self._good_in_fault = self._good_in_fault + 1 if (valid and in_order) else 0
            if self._good_in_fault >= need:
                self.rearms += 1
                self._leave_fault()          # answers this sample with 0 V, control from the next
        if k is not None:
            self._last_index = k if self._last_index is None else max(k, self._last_index)
        self._u_prev = 0.0
        self._last_cmd = (0.0, 0.0, False)
        return self._last_cmd

    def _reset_loop_state(self) -> None:
        if self._comp is not None:
            self._comp.reset()
        if self._learning is not None:
            self._learning.reset()
        self._x_ol[:] = 0.0
        self._u_prev = 0.0

    # ------------------------------------------------------------------ the sample
    def on_sample(self, sample_index: int, encoder_count: int, index_seen: bool, eddy_a_um: float,
                  eddy_b_um: float, rpm: float, now_s: float | None = None):
        """One control period: returns (voltage_b_v, voltage_d_v, saturated)."""
        cfg = self.config
        self._last_time_s = time.monotonic() if now_s is None else float(now_s)
        try:
            k = int(sample_index)
        except (TypeError, ValueError, OverflowError):
            k = None
        if self._mode == "fault":
            if k is not None and self._last_index is not None and k <= self._last_index:
                return (0.0, 0.0, False)                    # stale: neither counts nor resets the re-arm
            return self._fault_sample(k, self._sample_valid(encoder_count, eddy_a_um, eddy_b_um, rpm))
        # --- sample bookkeeping: duplicates, gaps
        if k is not None and self._last_index is not None:
            if k <= self._last_index:
                return self._last_cmd                       # duplicate / stale: answer again
            gap = k - self._last_index - 1
            if gap >= cfg.watchdog_periods:
                self.watchdog_trips += 1
                self._last_index = k                         # the re-arm counts in-order samples from here
                return self._fault(f"watchdog: {gap} samples missing before sample {k}")
            if gap > 0:
                self.dropouts += gap
        if k is not None:
            self._last_index = k
        self.samples_processed += 1
        # --- validate (NaN/inf -> dropout)
        valid = self._sample_valid(encoder_count, eddy_a_um, eddy_b_um, rpm)
        if valid:
            a, b, rpm_f, cnt = float(eddy_a_um), float(eddy_b_um), float(rpm), int(encoder_count)
        else:
            rpm_f, cnt = self._rpm, -1
        if not valid:
            self.dropouts += 1
            self._consecutive_dropouts += 1
            if self._consecutive_dropouts >= cfg.watchdog_periods:
                self.watchdog_trips += 1
                return self._fault(f"{self._consecutive_dropouts} consecutive invalid samples "
                                   "(NaN/inf or out of range)")
            if self._mode == "identifying":
                self.abort_identification("sensor dropout during the sweep")
            y = math.nan
        else:
            self._consecutive_dropouts = 0
            y = self._sin_phi * a + self._cos_phi * b          # eq. 6.1, vertical (actuator frame)
        # --- speed and angle
        if valid and (self._rpm <= 0 or abs(rpm_f - self._rpm) > 0.01 * cfg.rpm_tolerance_pct * self._rpm):
            self._rpm = rpm_f
            if self.gains is not None:
                self._speed_update(rpm_f)
        idx = bool(index_seen) and valid
        boundary = False
        if valid:
            # an index crossing this controller saw itself: index_seen turning true, or a wrap between two
            # valid samples with index_seen (module docstring, "Index acquisition"; section 7.5.3)
            crossed = idx and self._prev_idx is not None and (not self._prev_idx or cnt < self._last_count)
            if crossed:
                boundary = True
                if not self._index_seen:
                    self._index_seen = True
                    self._index_acquired_sample = k if k is not None else -1
            elif not idx and self._index_seen:
                # the encoder lost its absolute position (driver restart): stop tracking until the next index
                self._forget_index()
            self._prev_idx = idx
            self._last_count = cnt
        theta = (cnt + 0.5) * self._count_scale if (valid and self._index_seen) else math.nan
        if boundary and self._index_seen:
            if self._pending is not None:
                self._ref, self._pending = self._pending, None
                self._rebuild_profile()
            self._retarget(theta)
        # --- modes without control
        if self._mode == "identifying":
            return self._identification_sample(y)
        if self._mode != "tracking" or self._comp is None:
            self._u_prev = 0.0
            self._last_cmd = (0.0, 0.0, False)
            return self._last_cmd
        self.tracking_samples += 1
        return self._control_sample(y, theta)

    def _sample_valid(self, encoder_count, eddy_a_um, eddy_b_um, rpm) -> bool:
        """Finite probes, 0 < rpm < 20000, encoder count in 0..counts_per_rev-1."""
        try:
            a, b, rpm_f, cnt = float(eddy_a_um), float(eddy_b_um), float(rpm), int(encoder_count)
        except (TypeError, ValueError, OverflowError):
            return False
        return (math.isfinite(a) and math.isfinite(b) and math.isfinite(rpm_f) and 0 < rpm_f < 20000
                and 0 <= cnt < self.config.counts_per_rev)

    def _identification_sample(self, y: float):
        if self._ident_pending or self._sweep is None:
            self._u_prev = 0.0
            self._last_cmd = (0.0, 0.0, False)
            return self._last_cmd
        u = float(self._sweep[self._sweep_k])
        self._sweep_rpm = self._rpm
        u, sat = self._limit(u)
        self._sweep_u.append(u)
        self._sweep_y.append(y)
        self._sweep_k += 1
        if self._sweep_k >= self._sweep.size:
            self._ident_pending = True
        self._last_cmd = (-u, u, sat)
        return self._last_cmd

    def _limit(self, u: float):
        sat = False
        if u != u:
            u = 0.0
            sat = True
        lim = self._vlim
        if u > lim:
            u, sat = lim, True
        elif u < -lim:
            u, sat = -lim, True
        du = u - self._u_prev
        s = self._slew_v
        if du > s:
            u, sat = self._u_prev + s, True
        elif du < -s:
            u, sat = self._u_prev - s, True
        self._u_prev = u
        if sat:
            self.saturation_count += 1
        return u, sat

    def _control_sample(self, y: float, theta: float):
        comp, sp, lr = self._comp, self._speed, self._learning
        have_angle = theta == theta
        prof = self._profile if have_angle else None
        learning = self.config.learning and have_angle and lr is not None and lr.harmonics > 0
        # references (front bearing)
        if prof is not None and not learning:
            # thesis structure: the whole reference is triggered in advance by the lag (section 8.2)
            r_int = r_ff = prof.value_um(theta, sp.advance_rad)
        elif learning:
            r_int = r_ff = float(self._target[0].real)
        else:
            r_int = r_ff = 0.0
        u = comp.control_v(y, r_ff)
        s_now = r_int
        if learning:
            u += lr.output_v(theta)
            s_now = r_int + float(self._target_a @ lr._cos - self._target_b @ lr._sin)
        if self._ff is not None and have_angle:
            u -= self._ff.disturbance_input_v(theta, sp.omega_rad_s)      # eq. 7.25
        u_cmd, sat = self._limit(u)
        comp.update(u_cmd, y, r_int, integrate=not sat)
        nt = self._alias_rev.size
        if nt:
            p = self._u_pos
            alias = float(self._alias_rev @ self._u_hist[p + 1:p + 1 + nt])   # u(k-M) .. u(k-1)
            p = (p + 1) % nt
            self._u_hist[p] = u_cmd
            self._u_hist[p + nt] = u_cmd
            self._u_pos = p
        else:
            alias = 0.0
        if y == y:
            if learning and not sat:
                lr.learn(s_now - y + alias)
            # online estimates: uncontrolled-equivalent vibration and residual
            y_ol = float(self._c_ol @ self._x_ol)
            if have_angle:
                self._imb.update1(theta, y - y_ol)
                self._resid.update1(theta, y - (s_now if learning else (prof.value_um(theta) if prof else 0.0)))
                r_raw = prof.value_um(theta) if prof is not None else 0.0
                self._err_buf[self._err_i] = self.config.cutterhead_ratio * (r_raw - y)
                self._err_i = (self._err_i + 1) % self._err_buf.size
                self._err_n = min(self._err_n + 1, self._err_buf.size)
        np.dot(self._a_ol, self._x_ol, out=self._x_tmp)
        self._x_tmp += self._b_ol * u_cmd
        self._x_ol, self._x_tmp = self._x_tmp, self._x_ol
        if not math.isfinite(u_cmd):          # never NaN out
            return self._fault("internal error: non-finite voltage", rearmable=False)
        self._last_cmd = (-u_cmd, u_cmd, sat)
        return self._last_cmd

    # ------------------------------------------------------------------ status
    @property
    def mode(self) -> str:
        return self._mode

    def status(self) -> ControllerStatus:
        n = self._err_n
        rms = float(math.sqrt(np.mean(self._err_buf[:n] ** 2))) if n else 0.0
        reason = self._fault_reason if self._mode == "fault" else (self._last_rejection or self._ident_message)
        ratio = self.config.cutterhead_ratio
        return ControllerStatus(
            mode=self._mode, rms_tracking_error_um=rms,
            vibration_amplitude_um=ratio * self._resid.amplitude(),
            imbalance_amplitude_um=ratio * self._imb.amplitude(), imbalance_angle_rad=self._imb.angle_rad(),
            model_revision=self.model_revision, gain_revision=self.gain_revision,
            reference_revision=self._ref.revision if self._ref is not None else 0,
            samples_processed=self.samples_processed, saturation_count=self.saturation_count,
            rejected_references=self.rejected_references, watchdog_trips=self.watchdog_trips, dropouts=self.dropouts,
            fault_reason=reason, index_seen=self._index_seen, rpm=self._rpm,
            harmonics=self._learning.harmonics if self._learning is not None else 0,
            identification_pending=self._ident_pending, last_voltage_v=self._u_prev, rearms=self.rearms,
            last_fault_reason=self._last_fault_reason, index_acquired_sample=self._index_acquired_sample,
            tracking_samples=self.tracking_samples, **self._placement_status())

    def _placement_status(self) -> dict:
        pl = self.placement
        if pl is None:
            return {}
        return {"reference_offset_um": pl.offset_cutterhead_um, "reference_clipped_um": pl.clipped_um,
                "reference_residual_tir_um": pl.residual_tir_um}

    def imbalance_estimate(self) -> tuple:
        """(X um front bearing, theta_a rad) of the uncontrolled-equivalent once-per-rev vibration."""
        return self._imb.amplitude(), self._imb.angle_rad()


def learning_spectral_radius(gains: LqgGains, dtheta_rad: float, closed_loop_response: np.ndarray, mu: float,
                             plant_gain: float = 1.0, alias_taps: np.ndarray | None = None) -> float:
    """Spectral radius of model + LQG + harmonic learning (one resonator per harmonic).

    In rotating coordinates w_h = c_h e^{i h theta} the learning is time-invariant:
    w_h(k+1) = e^{i h dtheta} (w_h(k) + kappa_h e(k)), u_L = sum Re w_h, e = -y.  ``plant_gain``
    scales the plant's input (not the estimator's model) to test robustness to a gain error.
    """
    big_a, _, b_v, c_cl, c_u = closed_loop_matrices(gains)
    n = gains.model.order
    if plant_gain != 1.0:
        big_a = big_a.copy()
        a_only = gains.model.a @ np.eye(n, big_a.shape[0])        # [A, 0, 0]: the plant rows without the input
        big_a[:n, :] = a_only + plant_gain * (big_a[:n, :] - a_only)
        b_v = b_v.copy()
        b_v[:n] *= plant_gain
    m = big_a.shape[0]
    h_count = closed_loop_response.size
    nt = alias_taps.size if alias_taps is not None else 0
    d0 = m + 2 * h_count                      # delay line of the applied voltage (alias FIR)
    size = d0 + nt
    big = np.zeros((size, size))
    big[:m, :m] = big_a
    # applied voltage u = c_u x + sum_h Re w_h ; error seen by the learning e = -C_cl x + a . (u(k-1..k-M))
    err_row = np.zeros(size)
    err_row[:m] = -c_cl[0]
    if nt:
        err_row[d0:] = alias_taps
        big[d0, :m] = c_u[0]
        for k in range(h_count):
            big[d0, m + 2 * k] = 1.0
        for j in range(1, nt):
            big[d0 + j, d0 + j - 1] = 1.0
    for k in range(h_count):
        t = closed_loop_response[k]
        i = m + 2 * k
        big[:m, i] = b_v[:, 0]
        if abs(t) < 1e-9:
            continue
        kap = 2.0 * mu / t
        rot = np.exp(1j * (k + 1) * dtheta_rad)
        r = np.array([[rot.real, -rot.imag], [rot.imag, rot.real]])
        big[i:i + 2, i:i + 2] += r
        big[i:i + 2, :] += (r @ np.array([[kap.real], [kap.imag]])) @ err_row[None, :]
    return float(np.max(np.abs(np.linalg.eigvals(big))))


def measured_lag_s(model: StateSpaceModel) -> float:
    """The model's lag: time for its step response to reach 50 % of the final value (section 6.3: ~2 ms)."""
    n = 200
    x = np.zeros(model.order)
    a, b, c = model.a, model.b.ravel(), model.c.ravel()
    final = model.dc_gain_um_per_v()
    for k in range(n):
        y = float(c @ x)
        if final != 0 and y / final >= 0.5:
            return k * model.sample_period_s
        x = a @ x + b
    return 0.0
