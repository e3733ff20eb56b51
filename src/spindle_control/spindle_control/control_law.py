"""The control law: LQG compensator + harmonic learning + vibration feedforward, and the online estimates.

Per sample, with y the probe reading (eq. 6.1) and theta the encoder angle:

    u = -K_x x_e - K_i i + K_r r_adv      LQG tracking with integral action (eq. 7.22b, lqg.py)
        + u_L(theta)                       harmonic learning / internal model (disturbance.py)
        - u_d(theta)                       thesis vibration feedforward (eq. 7.25, optional)

then the output limits, and the compensator's time update with the voltage actually applied
(integrator frozen while saturated).  Choices:

* Without learning the whole reference is advanced by the lag (section 8.2); with learning the
  target is the band-limited s(theta) of the reference schedule and the learning removes the
  periodic error, so the LQG is soft (docs/controller/safety.md, tuning).
* With the inter-sample model the learning sees the *baseband* output: the probe reading minus
  the folded images of the hold, an FIR on the applied voltage (docs/controller/inter-sample.md).
  When the sample carries the probe readings within its period (``y_sub``), the error is
  demodulated at each of those M instants and averaged instead: the images at h w + n 2 pi / Ts
  then cancel exactly (n not a multiple of M), from measurements rather than from the model.
  Without the inter-sample model the learned band is narrowed (``band_config``): the hold's
  images of harmonics near the Nyquist frequency move the spindle between the samples unseen.
* Online estimates: the uncontrolled-equivalent once-per-revolution vibration (probe minus what
  the model says the applied voltage did) for the imbalance, the residual vibration, and the rms
  tracking error over the last revolution (cutterhead, x 1.26).
* Without the angle (no index yet) only the LQG acts, regulating to 0 um.
* ``predict``: the command horizon, the next H voltages if no measurement arrives (horizon.py);
  ``correct_applied``: the voltage the driver reports it applied replaces the one meant.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from planer_tools.machine_facts import TWO_PI

from .controller_config import ControllerConfig
from .design import SpeedDesign, measured_lag_s
from .disturbance import HarmonicLearning, ImbalanceFeedforward, SynchronousEstimator, harmonic_count
from .horizon import HorizonPredictor, InnovationModel
from .inter_sample import ALIAS_TAPS, InterSampleModel
from .lqg import LqgCompensator, LqgGains
from .reference import ReferenceProfile

__all__ = ["ControlLaw"]

# A period whose applied voltage departs from the law's by more than this was not this law's (held or
# 0 V by the driver, a refused command): its predictions stay within 0.44 V of the fresh answer 200
# samples ahead (docs/controller/horizon.md).  The learning then waits a revolution after the last such
# period: its error was caused by voltages it did not choose, and learning from it winds it up.
APPLIED_DEPARTURE_V = 1.0
BLIND_MIN_HARMONICS = 2      # without an inter-sample model: learn at least this many harmonics


class ControlLaw:
    """LQG + learning + feedforward on one model and speed (see module docstring)."""

    def __init__(self, config: ControllerConfig):
        self.config = config
        self._ts = config.control_period_s
        self.gains: LqgGains | None = None
        self.comp: LqgCompensator | None = None
        self.speed: SpeedDesign | None = None
        self.learning: HarmonicLearning | None = None
        self.inter_sample: InterSampleModel | None = None
        self.lag_s = 0.0
        self.alias_taps: np.ndarray | None = None
        self._target = np.zeros(1, dtype=complex)
        self._target_a = np.zeros(0)
        self._target_b = np.zeros(0)
        self._ff_manual: tuple | None = None
        self.ff: ImbalanceFeedforward | None = None
        self.imbalance = SynchronousEstimator(1)
        self.residual = SynchronousEstimator(1)
        self._x_ol = np.zeros(0)
        self._x_tmp = np.zeros(0)
        self._err_buf = np.zeros(0)
        self._err_i = 0
        self._err_n = 0
        self.horizon: HorizonPredictor | None = None
        self.innovation: InnovationModel | None = None     # expected innovation, for the horizon
        self._zero_h = np.zeros(0)
        self._sub_m = 0
        self._sub_back = np.zeros(0)
        self._theta = float("nan")       # the last step's angle, learning state and reference (for predict)
        self._learning_on = False
        self._profile: ReferenceProfile | None = None
        self._learn_hold = 0             # samples the learning still waits (voltages it did not choose)

    # ------------------------------------------------------------------ design
    def install(self, gains: LqgGains, inter_sample: InterSampleModel | None) -> None:
        """New gains (and model); the speed design is dropped until ``set_speed``."""
        self.gains = gains
        self.inter_sample = inter_sample
        self.comp = LqgCompensator(gains)
        m = gains.model
        self.lag_s = self.config.lag_advance_s if self.config.lag_advance_s is not None else measured_lag_s(m)
        self._x_ol = np.zeros(m.order)
        self._x_tmp = np.zeros(m.order)
        grey = inter_sample if self.config.inter_sample_correction else None
        self.alias_taps = None                 # per speed (the learned harmonics), from set_speed
        nt = ALIAS_TAPS if grey is not None else 0
        self._alias_rev = np.zeros(nt)
        self._u_hist = np.zeros(2 * nt)
        self._u_pos = 0
        self._a_ol = np.ascontiguousarray(m.a)
        self._b_ol = np.ascontiguousarray(m.b.ravel())
        self._c_ol = np.ascontiguousarray(m.c.ravel())
        h = self.config.horizon_samples
        cur = gains.current_estimator
        self.horizon = HorizonPredictor(m.a, m.b, m.c, gains.kx, h, ki=gains.ki, m_gain=gains.m_gain if cur else None,
                                        l_gain=None if cur else gains.l_gain) if h > 0 else None
        self.innovation = None
        self.speed = None
        self.learning = None

    @property
    def harmonics(self) -> int:
        return self.learning.harmonics if self.learning is not None else 0

    def band_config(self, config: ControllerConfig, rpm: float) -> ControllerConfig:
        """``config`` with the learned band narrowed when there is no inter-sample model.

        Without one the targets are met at the samples, and the hold's images of a harmonic at f
        (at 1/Ts - f, 1/Ts + f, ..., with 1/h of its size) move the spindle between them in a way no
        1 kHz sample shows; the nearer f is to the Nyquist frequency, the nearer and larger its first
        image (a mode near 500 Hz, on either side, is where the family's first modes lie).  So the
        learning can keep to ``blind_nyquist_fraction`` of the Nyquist frequency (0.2 on the family's
        plants, docs/controller/inter-sample.md), and to at least ``BLIND_MIN_HARMONICS`` harmonics (the
        constant and two harmonics pass through four knife constraints, eq. 7.4).  Off by default (1.0):
        on the rig without readings the full band tracks the knives better (1.13 against 1.23 % at 3000
        rpm) and the samples far better (status rms 0.38 against 3.2 um).
        """
        if self.inter_sample is not None and config.inter_sample_correction:
            return config
        need = BLIND_MIN_HARMONICS * 2.0 * self._ts * rpm / 60.0 + 1e-9      # fraction giving that many harmonics
        frac = min(config.learning_nyquist_fraction, max(config.blind_nyquist_fraction, need))
        return config if frac == config.learning_nyquist_fraction else replace(config, learning_nyquist_fraction=frac)

    def set_speed(self, rpm: float) -> None:
        """Speed design, learning (keeping what was learned) and estimators for ``rpm``."""
        old = self.learning
        grey = self.inter_sample if self.config.inter_sample_correction else None
        if grey is not None:          # the hold's folded images at this speed's learned harmonics
            h = harmonic_count(rpm, self._ts, self.config.max_harmonics, self.config.learning_nyquist_fraction)
            self.alias_taps = grey.alias_fir(TWO_PI * rpm / 60.0 * np.arange(1, h + 1), ALIAS_TAPS)
            self._alias_rev[:] = self.alias_taps[::-1]
        self.speed = sp = SpeedDesign(self.gains, self.band_config(self.config, rpm), rpm, self.lag_s, grey,
                                      self.alias_taps)
        self.learning = HarmonicLearning(sp.closed_loop_response, sp.learning_step, self.config.learning_leak)
        if old is not None and old.harmonics and self.learning.harmonics:
            k = min(old.harmonics, self.learning.harmonics)
            # keep what was learned (mostly the imbalance, which scales with speed^2: restart from it)
            c = np.zeros(self.learning.harmonics, dtype=complex)
            c[:k] = (old.coefficients - (old.a0 + 1j * old.b0))[:k]
            self.learning.a[:] = c.real
            self.learning.b[:] = c.imag
        n_rev = max(1, int(round(60.0 / rpm / self._ts)))
        self._err_buf = np.zeros(n_rev)
        self._err_i = 0
        self._err_n = 0
        tau = self.config.estimator_time_revs * n_rev
        self.imbalance = SynchronousEstimator(1, tau)
        self.residual = SynchronousEstimator(1, tau)
        if self.horizon is not None:
            self.horizon.set_speed(sp.omega_rad_s * self._ts, self.learning.harmonics)
            self.innovation = InnovationModel(self.learning.harmonics, tau)
            self._zero_h = np.zeros(self.learning.harmonics)

    def learning_design(self, config: ControllerConfig) -> SpeedDesign | None:
        """The learning step re-designed for ``config`` at the current speed (kernel unchanged)."""
        cur = self.speed
        if cur is None or self.gains is None:
            return None
        speed = SpeedDesign(self.gains, self.band_config(config, cur.rpm), cur.rpm, self.lag_s, None, self.alias_taps)
        speed.kernel_taus_s, speed.kernel = cur.kernel_taus_s, cur.kernel   # unchanged by the gain
        return speed

    def use_learning_design(self, speed: SpeedDesign) -> None:
        self.speed = speed
        self.learning.set_gain(speed.learning_step)

    def set_target(self, target: np.ndarray) -> None:
        """Target phasors [mean, h = 1..H] from the reference schedule; the learning's model-based
        part c_h0 = S_h / T_h follows it."""
        sp, lr = self.speed, self.learning
        self._target = target
        self._target_a = np.ascontiguousarray(self._target[1:].real)
        self._target_b = np.ascontiguousarray(self._target[1:].imag)
        if lr is not None and lr.harmonics:
            t = sp.closed_loop_response
            c0 = np.where(np.abs(t) > 1e-9, self._target[1:] / np.where(np.abs(t) > 1e-9, t, 1.0), 0.0)
            lr.set_baseline(c0, shift_learned=True)

    def set_feedforward(self, amplitude_um: float, angle_rad: float) -> None:
        """Predetermined vibration X [um] and imbalance angle theta_a (eq. 7.23)."""
        self._ff_manual = (float(amplitude_um), float(angle_rad))
        self.rebuild_ff()

    def rebuild_ff(self) -> None:
        """u_d = X cos(theta - theta_a) / G_s (eq. 7.23-7.24), advanced by the lag."""
        self.ff = None
        if not self.config.feedforward or self.gains is None:
            return
        g = self.gains.model.dc_gain_um_per_v()
        if self._ff_manual is not None:
            self.ff = ImbalanceFeedforward(self._ff_manual[0], self._ff_manual[1], g, self.lag_s)

    def reset(self) -> None:
        """Loop states from zero (estimator, integrator, learned transient; the model-based part stays)."""
        if self.comp is not None:
            self.comp.reset()
        if self.learning is not None:
            self.learning.reset()
        self._learn_hold = 0
        self._x_ol[:] = 0.0

    # ------------------------------------------------------------------ the sample
    def step(self, y: float, theta: float, profile: ReferenceProfile | None, limit,
             y_sub: np.ndarray | None = None) -> tuple[float, bool]:
        """One sample: (u applied, saturated).  ``y`` NaN = dropout, ``theta`` NaN = no angle;
        ``limit(u) -> (u, saturated)`` is the output limiter; ``y_sub``: the displacement at M equal
        steps within the period this sample closes (the last is ``y``), None = not read."""
        comp, sp, lr = self.comp, self.speed, self.learning
        have_angle = theta == theta
        prof = profile if have_angle else None
        learning = self.config.learning and have_angle and lr is not None and lr.harmonics > 0
        # references (front bearing)
        if prof is not None and not learning:
            # thesis structure: the whole reference is triggered in advance by the lag (section 8.2)
            r_int = r_ff = prof.value_um(theta, sp.advance_rad)
        elif learning:
            r_int = r_ff = float(self._target[0].real)
        else:
            r_int = r_ff = 0.0
        u = comp.control_v(y, r_ff)                                        # eq. 7.22b
        s_now = r_int
        if learning:
            u += lr.output_v(theta)
            s_now = r_int + float(self._target_a @ lr._cos - self._target_b @ lr._sin)
        if self.innovation is not None and have_angle and y == y:
            if learning:
                self.innovation.update(theta, comp.last_innovation_um, lr._cos, lr._sin)
            else:
                self.innovation.update(theta, comp.last_innovation_um)
        if self.ff is not None and have_angle:
            u -= self.ff.disturbance_input_v(theta, sp.omega_rad_s)       # eq. 7.25
        u_cmd, sat = limit(u)
        comp.update(u_cmd, y, r_int, integrate=not sat)                    # eq. 7.19, 7.8
        self._theta, self._learning_on, self._profile = theta, learning, prof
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
            if self._learn_hold:
                self._learn_hold -= 1
            elif learning and not sat:
                if y_sub is not None and self.inter_sample is not None and y_sub.size >= 2:
                    self._learn_within_period(y_sub, theta, sp.omega_rad_s)
                else:
                    lr.learn(s_now - y + alias)
            # online estimates: uncontrolled-equivalent vibration and residual
            y_ol = float(self._c_ol @ self._x_ol)
            if have_angle:
                self.imbalance.update1(theta, y - y_ol)
                self.residual.update1(theta, y - (s_now if learning else (prof.value_um(theta) if prof else 0.0)))
                r_raw = prof.value_um(theta) if prof is not None else 0.0
                self._err_buf[self._err_i] = self.config.cutterhead_ratio * (r_raw - y)
                self._err_i = (self._err_i + 1) % self._err_buf.size
                self._err_n = min(self._err_n + 1, self._err_buf.size)
        np.dot(self._a_ol, self._x_ol, out=self._x_tmp)
        self._x_tmp += self._b_ol * u_cmd
        self._x_ol, self._x_tmp = self._x_tmp, self._x_ol
        return u_cmd, sat

    def _learn_within_period(self, y_sub: np.ndarray, theta: float, omega_rad_s: float) -> None:
        """The learning's error demodulated at the M probe instants of the period and averaged:
        E_h = mean_j (s(theta_j) - y_j) e^{-i h theta_j}, theta_j = theta - omega (Ts - tau_j)."""
        m = y_sub.size
        if self._sub_m != m:
            self._sub_m = m
            self._sub_back = (m - 1 - np.arange(m)) * (self._ts / m)     # Ts - tau_j
        lr = self.learning
        ph = np.outer(lr._h, theta - omega_rad_s * self._sub_back)      # (H, M)
        c, s = np.cos(ph), np.sin(ph)
        target = float(self._target[0].real) + self._target_a @ c - self._target_b @ s
        e = target - y_sub
        lr.learn_phasors(c @ e / m, -(s @ e) / m)

    def correct_applied(self, delta_v: float) -> None:
        """The driver applied u + ``delta_v`` instead of the last step's u: the time updates that used
        u (compensator, open-loop model, alias history) take the voltage actually applied."""
        self.comp.correct_applied(delta_v)
        self._x_ol += self._b_ol * delta_v
        if abs(delta_v) > APPLIED_DEPARTURE_V and self.speed is not None:
            self._learn_hold = int(math.ceil(TWO_PI / (self.speed.omega_rad_s * self._ts)))
        if self._alias_rev.size:
            nt, p = self._alias_rev.size, self._u_pos
            self._u_hist[p] += delta_v
            self._u_hist[p + nt] += delta_v

    def predict(self) -> np.ndarray | None:
        """u for the H samples after the last ``step`` if no measurement arrives, each expected as the
        estimator's output plus the innovation model at its angle (horizon.py); None without a horizon
        or before the speed design."""
        hz, comp, sp = self.horizon, self.comp, self.speed
        if hz is None or comp is None or sp is None or hz.dtheta_rad is None:
            return None
        g, theta, nu = comp.gains, self._theta, self.innovation
        d = None
        if self.ff is not None and theta == theta:
            ff = self.ff
            d = ff.amplitude_um / ff.static_gain_um_per_v * complex(
                math.cos(theta + sp.omega_rad_s * ff.advance_s - ff.angle_rad),
                math.sin(theta + sp.omega_rad_s * ff.advance_s - ff.angle_rad))   # eq. 7.23-7.25 ahead
        have_nu = nu is not None and nu.samples > 0
        v0 = nu.mean_um if have_nu else 0.0
        if self._learning_on:
            r0 = float(self._target[0].real)      # the integrator's reference (eq. 7.8) and K_r's
            lr = self.learning                    # its cos, sin of h theta_k are cached
            innov = nu.phasors_at(theta, lr._cos, lr._sin) if have_nu else (self._zero_h, self._zero_h)
            return hz.predict_periodic(comp.predicted_state, comp.integral_um, lr.phasors_now(), innov,
                                       g.kr * r0, v0, r0, d)
        r: np.ndarray | float = 0.0
        w = np.zeros(hz.samples)
        if self._profile is not None:
            r = self._profile.values_um(hz.future_angles_rad(theta), sp.advance_rad)
            w += g.kr * r
        if d is not None:
            w -= hz.first_harmonic_v(d)
        v = None
        if have_nu:
            v = hz.periodic_v(*nu.phasors_at(theta)) if theta == theta else np.zeros(hz.samples)
            v += v0                                                         # the expected innovation
        return hz.predict(comp.predicted_state, comp.integral_um, w, v, r)

    # ------------------------------------------------------------------ estimates
    def imbalance_phasor(self) -> complex:
        return complex(self.imbalance.phasors[0]) if self.imbalance.samples > 0 else 0j

    def rms_error_um(self) -> float:
        """rms tracking error over the last revolution, cutterhead [um]."""
        n = self._err_n
        return float(math.sqrt(np.mean(self._err_buf[:n] ** 2))) if n else 0.0
