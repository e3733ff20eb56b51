"""Imbalance cancellation: the thesis' feedforward (section 7.4) and what it names as missing.

1. ``estimate_vibration`` + ``ImbalanceFeedforward`` - the thesis' hybrid scheme, eq. 7.23-7.25:
   the vibration amplitude X and the imbalance angle theta_a are predetermined from
   encoder-synchronised samples of the uncontrolled spindle (the thesis averaged the positive
   peaks and their angles; a least-squares fit of X cos(theta - theta_a) + offset is the same
   estimate for a sinusoid and is not biased by noise on the peaks), the vibration is regenerated
   as y = X cos(theta - theta_a) (eq. 7.23), converted to voltage through the static gain,
   u_d = y / G_s (eq. 7.24), and subtracted from the LQG voltage (eq. 7.25).  Choice beyond the
   thesis: the regenerated vibration can be advanced by the system lag (section 8.2), which the
   thesis blames for the incomplete cancellation (section 7.7).
2. ``SynchronousEstimator`` - online, encoder-synchronised estimate of a once-per-revolution (and
   harmonic) component with exponential forgetting.  The controller uses it for the imbalance
   estimate (the probe reading minus what the model says the applied voltage did, i.e. the
   uncontrolled-equivalent vibration) and for the residual vibration it reports.
3. ``HarmonicLearning`` - the internal-model / repetitive term the thesis calls for ("the
   observer would at least need to be augmented with the dynamic model of the disturbance",
   section 7.5.3): one complex coefficient per spindle harmonic h = 1..H below the Nyquist
   frequency, u_L = sum_h Re(c_h e^{i h theta}) with theta the encoder angle, updated every
   sample from the tracking error e = s(theta) - y by
       c_h <- c_h + 2 mu e e^{-i h theta} / T_h  - lambda (c_h - c_h0)
   where T_h is the closed-loop response (model + LQG) from this voltage to the probe output at
   h times the spindle frequency.  Averaged over a revolution each harmonic's error decays by
   (1 - mu) per sample when the model is right, and converges for any model whose phase error at
   h is below 90 deg.  The update is a resonator at every harmonic in the error loop, i.e. the
   internal model of every periodic signal (run-out reference and imbalance alike), so periodic
   errors from both are driven to zero at the samples.  c_h0 = S_h / T_h is the model-based
   feedforward of the reference's harmonics S_h (the learning only corrects what the model gets
   wrong: hysteresis, gain error, the imbalance).  The leak lambda pulls towards c_h0 so that
   unobservable directions cannot drift.
"""
from __future__ import annotations

import math

import numpy as np
from planer_tools.machine_facts import TWO_PI

__all__ = ["estimate_vibration", "ImbalanceFeedforward", "SynchronousEstimator", "HarmonicLearning",
           "harmonic_count"]



def harmonic_count(rpm: float, sample_period_s: float, max_harmonics: int, nyquist_fraction: float) -> int:
    """Number of spindle harmonics h with h f_spindle <= nyquist_fraction x Nyquist."""
    f1 = rpm / 60.0
    if f1 <= 0:
        return 0
    return int(max(0, min(max_harmonics, math.floor(nyquist_fraction * 0.5 / sample_period_s / f1 + 1e-9))))


def estimate_vibration(angles_rad, displacement_um):
    """(X um, theta_a rad, offset um) of y = X cos(theta - theta_a) + offset by least squares (eq. 7.23)."""
    th = np.asarray(angles_rad, dtype=float)
    y = np.asarray(displacement_um, dtype=float)
    ok = np.isfinite(th) & np.isfinite(y)
    if ok.sum() < 8:
        raise ValueError("estimate_vibration: need at least 8 finite encoder-synchronised samples")
    th, y = th[ok], y[ok]
    phi = np.column_stack([np.cos(th), np.sin(th), np.ones_like(th)])
    (a, b, off), *_ = np.linalg.lstsq(phi, y, rcond=None)
    # a cos + b sin = X cos(theta - theta_a) with X = |a + ib|, theta_a = atan2(b, a)
    return float(math.hypot(a, b)), float(math.atan2(b, a) % TWO_PI), float(off)


class ImbalanceFeedforward:
    """Eq. 7.23-7.25: u_d = X cos(theta + omega t_adv - theta_a) / G_s, subtracted from u."""

    def __init__(self, amplitude_um: float, angle_rad: float, static_gain_um_per_v: float, advance_s: float = 0.0):
        for name, v in (("amplitude_um", amplitude_um), ("angle_rad", angle_rad),
                        ("static_gain_um_per_v", static_gain_um_per_v), ("advance_s", advance_s)):
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"ImbalanceFeedforward.{name} = {v!r}: expected a finite number")
        if amplitude_um < 0 or static_gain_um_per_v == 0:
            raise ValueError("ImbalanceFeedforward: amplitude_um must be >= 0 and static_gain_um_per_v non-zero")
        self.amplitude_um = float(amplitude_um)
        self.angle_rad = float(angle_rad)
        self.static_gain_um_per_v = float(static_gain_um_per_v)
        self.advance_s = float(advance_s)

    def disturbance_input_v(self, theta_rad: float, omega_rad_s: float) -> float:
        y = self.amplitude_um * math.cos(theta_rad + omega_rad_s * self.advance_s - self.angle_rad)  # eq. 7.23
        return y / self.static_gain_um_per_v                                                          # eq. 7.24


class SynchronousEstimator:
    """Exponentially forgetting estimate of the harmonic phasors of a signal against the encoder angle.

    x(theta) ~ sum_h Re(P_h e^{i h theta}); P_h is updated each sample with forgetting ``1/time_samples``.
    """

    def __init__(self, harmonics: int = 1, time_samples: float = 500.0):
        self.harmonics = int(harmonics)
        self._h = np.arange(1, self.harmonics + 1, dtype=float)
        self._g = 1.0 / float(time_samples)
        self.phasors = np.zeros(self.harmonics, dtype=complex)
        self.samples = 0

    def reset(self) -> None:
        self.phasors[:] = 0.0
        self.samples = 0

    def update(self, theta_rad: float, value: float) -> None:
        g = max(self._g, 1.0 / (self.samples + 1))
        z = np.exp(-1j * self._h * theta_rad)
        self.phasors += g * (2.0 * value * z - self.phasors)
        self.samples += 1

    def update1(self, theta_rad: float, value: float) -> None:
        """Cheap path for a single harmonic (no numpy)."""
        g = max(self._g, 1.0 / (self.samples + 1))
        p = complex(self.phasors[0])
        p += g * (2.0 * value * complex(math.cos(theta_rad), -math.sin(theta_rad)) - p)
        self.phasors[0] = p
        self.samples += 1

    def amplitude(self, h: int = 1) -> float:
        return float(abs(self.phasors[h - 1]))

    def angle_rad(self, h: int = 1) -> float:
        """theta_a with x = X cos(h theta - theta_a)."""
        return float((-np.angle(self.phasors[h - 1])) % TWO_PI)


class HarmonicLearning:
    """Per-harmonic repetitive (learning) term on preallocated buffers (see module docstring)."""

    def __init__(self, closed_loop_response: np.ndarray, gain: float = 0.02, leak: float = 1e-5):
        t = np.asarray(closed_loop_response, dtype=complex)
        self.harmonics = t.size
        self._h = np.arange(1, t.size + 1, dtype=float)
        self.closed_loop_response = t
        self.set_gain(gain)
        self.leak = float(leak)
        self.a = np.zeros(t.size)      # Re c_h
        self.b = np.zeros(t.size)      # Im c_h
        self.a0 = np.zeros(t.size)
        self.b0 = np.zeros(t.size)
        self._ph = np.zeros(t.size)
        self._cos = np.zeros(t.size)
        self._sin = np.zeros(t.size)
        self._t1 = np.zeros(t.size)
        self._t2 = np.zeros(t.size)
        self.updates = 0

    def set_gain(self, gain: float) -> None:
        """Per-sample step mu: kappa_h = 2 mu / T_h (the learned coefficients are kept)."""
        t = self.closed_loop_response
        kappa = np.where(np.abs(t) > 1e-9, 2.0 * gain / np.where(np.abs(t) > 1e-9, t, 1.0), 0.0)
        self._p = np.ascontiguousarray(kappa.real)
        self._q = np.ascontiguousarray(kappa.imag)
        self.gain = float(gain)

    @property
    def coefficients(self) -> np.ndarray:
        return self.a + 1j * self.b

    def set_baseline(self, c0: np.ndarray, shift_learned: bool = True) -> None:
        """Model-based feedforward c_h0; with ``shift_learned`` the learned correction is kept."""
        c0 = np.asarray(c0, dtype=complex)
        if shift_learned:
            self.a += c0.real - self.a0
            self.b += c0.imag - self.b0
        else:
            self.a[:] = c0.real
            self.b[:] = c0.imag
        self.a0[:] = c0.real
        self.b0[:] = c0.imag

    def reset(self) -> None:
        self.a[:] = self.a0
        self.b[:] = self.b0
        self.updates = 0

    def output_v(self, theta_rad: float) -> float:
        """u_L(theta) = sum Re(c_h e^{i h theta}); also caches cos/sin for ``learn``."""
        np.multiply(self._h, theta_rad, out=self._ph)
        np.cos(self._ph, out=self._cos)
        np.sin(self._ph, out=self._sin)
        return float(self.a @ self._cos - self.b @ self._sin)

    def phasors_now(self) -> tuple[np.ndarray, np.ndarray]:
        """(Re, Im) of c_h e^{i h theta} at the angle of the last ``output_v``."""
        c, s = self._cos, self._sin
        return self.a * c - self.b * s, self.a * s + self.b * c

    def learn_phasors(self, error_re: np.ndarray, error_im: np.ndarray) -> None:
        """c_h += kappa_h E_h for an error already demodulated per harmonic, E_h = mean e e^{-i h theta}
        over instants of its own (the probe readings within a period), with leak to c_h0."""
        p, q, t1 = self._p, self._q, self._t1
        np.multiply(p, error_re, out=t1)
        t1 -= q * error_im
        self.a += t1
        np.multiply(q, error_re, out=t1)
        t1 += p * error_im
        self.b += t1
        if self.leak:
            lk = self.leak
            self.a += lk * (self.a0 - self.a)
            self.b += lk * (self.b0 - self.b)
        self.updates += 1

    def learn(self, error_um: float) -> None:
        """c_h += kappa_h e e^{-i h theta} (theta of the last ``output_v``), with leak to c_h0."""
        c, s, p, q, t1, t2 = self._cos, self._sin, self._p, self._q, self._t1, self._t2
        # kappa conj(z) = (p c + q s) + i (q c - p s)
        np.multiply(p, c, out=t1)
        np.multiply(q, s, out=t2)
        t1 += t2
        t1 *= error_um
        self.a += t1
        np.multiply(q, c, out=t1)
        np.multiply(p, s, out=t2)
        t1 -= t2
        t1 *= error_um
        self.b += t1
        if self.leak:
            lk = self.leak
            np.subtract(self.a0, self.a, out=t1)
            t1 *= lk
            self.a += t1
            np.subtract(self.b0, self.b, out=t1)
            t1 *= lk
            self.b += t1
        self.updates += 1
