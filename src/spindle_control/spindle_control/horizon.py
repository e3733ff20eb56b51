"""The command horizon: the voltages the controller would command for the next H samples if no
measurement arrived, in closed form.

Without a measurement the loop cannot know y, but it can expect it: the estimator's own output
C x_j plus the innovation it has been seeing at that angle, v_j = nu(theta_j), where nu(theta) is
the innovation's encoder-synchronised mean (``InnovationModel``: the periodic disturbance the
model does not contain, mostly the imbalance).  With y_j = C x_j + v_j the current estimator
(x_f = x + M v), eq. 7.22b, the time update (eq. 7.19) and the integrator (eq. 7.8) run forward
as one linear system in z = [x; i] (the learning holds its coefficients):

    u_j     = -K_a z_j + w_j - K_x M v_j                      j = 1..H   (sample k + j)
    z_{j+1} = F_a z_j + g_w w_j + g_v v_j + g_r r_j
    F_a = [[A - B K_x, -B K_i], [-C, 1]],  g_w = [B; 0],  g_v = [(A - B K_x) M; -1],  g_r = [0; 1]

(the predictor-form estimator: g_v = [L; -1], no M term in u).  w_j is what is known ahead from
the encoder angle and speed, K_r r_ff(theta_j) + u_L(theta_j) - u_d(theta_j), and r_j the
integrator's reference.  Stacked, u = Phi z_1 + Gamma_w w + Gamma_v v + Gamma_r r with
Phi[j] = -K_a F_a^(j-1) and lower-triangular Toeplitz Gamma_c (diagonal d_c, below it
-K_a F_a^(d-1) g_c), all precomputed per gain design; with the learning on, w, v and r are constants
and periodic terms, and ``predict_periodic`` makes it one product with a matrix built per speed.
Expecting y matters: holding the integrator (y unknown) while the tracked pulses pass makes a
prediction two samples ahead 0.24 V wrong instead of 0.013 V (rig, 3000 rpm), and a driver that
alternates between predictions of different ages turns that into tracking error.  The periodic
terms at the H future angles come from precomputed e^(i h j omega T_s) (per speed).  Choice: the
prediction is linear; the controller clamps it to the rated range afterwards and the driver
slew-limits it as it applies it (docs/controller/horizon.md).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["HorizonPredictor", "InnovationModel"]


class InnovationModel:
    """The innovation's mean against the encoder angle, nu(theta) = nu_0 + sum_h Re(N_h e^(i h theta)),
    with exponential forgetting (the ``SynchronousEstimator`` average plus a mean, on buffers).

    Parameters
    ----------
    harmonics : int
        Number of spindle harmonics h = 1..harmonics (below the Nyquist frequency).
    time_samples : float
        Forgetting time constant in samples (>= 1).
    """

    def __init__(self, harmonics: int, time_samples: float):
        if not (math.isfinite(time_samples) and time_samples >= 1):
            raise ValueError(f"InnovationModel: time_samples = {time_samples!r}: expected >= 1")
        n = max(int(harmonics), 0)
        self._h = np.arange(1, n + 1, dtype=float)
        self._g = 1.0 / float(time_samples)
        self.mean_um = 0.0
        self.re = np.zeros(n)            # Re N_h
        self.im = np.zeros(n)            # Im N_h
        self._c = np.zeros(n)
        self._s = np.zeros(n)
        self._t = np.zeros(n)
        self.samples = 0

    def update(self, theta_rad: float, innovation_um: float, cos_h=None, sin_h=None) -> None:
        """One innovation at the encoder angle ``theta_rad``: N_h += g (2 nu e^(-i h theta) - N_h).
        ``cos_h``, ``sin_h``: cos(h theta), sin(h theta) if the caller has them (the learning's)."""
        g = max(self._g, 1.0 / (self.samples + 1))
        if cos_h is None:
            c, s = self._c, self._s
            np.multiply(self._h, theta_rad, out=c)
            np.sin(c, out=s)
            np.cos(c, out=c)
        else:
            c, s = cos_h, sin_h
        gv = 2.0 * g * innovation_um
        t = self._t
        self.re *= 1.0 - g
        np.multiply(c, gv, out=t)
        self.re += t
        self.im *= 1.0 - g
        np.multiply(s, gv, out=t)
        self.im -= t
        self.mean_um += g * (innovation_um - self.mean_um)
        self.samples += 1

    def value_um(self, theta_rad: float) -> float:
        """nu(theta)."""
        ph = self._h * theta_rad
        return float(self.mean_um + self.re @ np.cos(ph) - self.im @ np.sin(ph))

    def phasors_at(self, theta_rad: float, cos_h=None, sin_h=None) -> tuple[np.ndarray, np.ndarray]:
        """(Re, Im) of N_h e^(i h theta): the phasors ``HorizonPredictor.periodic_v`` advances;
        ``cos_h``, ``sin_h`` as in ``update``."""
        if cos_h is None:
            ph = self._h * theta_rad
            cos_h, sin_h = np.cos(ph), np.sin(ph)
        return self.re * cos_h - self.im * sin_h, self.re * sin_h + self.im * cos_h


class HorizonPredictor:
    """Closed-form H-step prediction of the compensator's voltage (see module docstring).

    Parameters
    ----------
    a, b, c : ndarray
        The model's state matrix (n, n), input vector (n,) or (n, 1) and output vector (n,) or (1, n).
    kx : ndarray
        State-feedback gain (n,).
    samples : int
        H, the number of future samples predicted (>= 1).
    ki : float
        Integrator gain (eq. 7.22b; 0 = no integral action).
    m_gain : ndarray, optional
        Current-estimator gain M (x_e(k|k) = x_e(k) + M nu); None with ``l_gain`` for the predictor form.
    l_gain : ndarray, optional
        Predictor-form estimator gain L (x_e(k+1) = A x_e + B u + L nu); used when ``m_gain`` is None.
    """

    def __init__(self, a, b, c, kx, samples: int, ki: float = 0.0, m_gain=None, l_gain=None):
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.asarray(b, dtype=float).reshape(-1)
        c = np.asarray(c, dtype=float).reshape(-1)
        kx = np.asarray(kx, dtype=float).reshape(-1)
        h = int(samples)
        if h < 1:
            raise ValueError(f"HorizonPredictor: samples = {samples!r}: expected >= 1")
        n = a.shape[0]
        f = a - np.outer(b, kx)
        fa = np.zeros((n + 1, n + 1))
        fa[:n, :n] = f
        fa[:n, n] = -b * float(ki)
        fa[n, :n] = -c
        fa[n, n] = 1.0
        ka = np.append(kx, float(ki))
        if m_gain is not None:
            m = np.asarray(m_gain, dtype=float).reshape(-1)
            g_v, d_v = np.append(f @ m, -1.0), -float(kx @ m)
        else:
            lg = np.zeros(n) if l_gain is None else np.asarray(l_gain, dtype=float).reshape(-1)
            g_v, d_v = np.append(lg, -1.0), 0.0
        inputs = ((np.append(b, 0.0), 1.0), (g_v, d_v), (np.append(np.zeros(n), 1.0), 0.0))   # w, v, r
        phi = np.empty((h, n + 1))
        markov = np.empty((h, 3))             # -K_a F_a^(j-1) g_c, j = 1..H
        row = -ka
        for j in range(h):
            phi[j] = row
            markov[j] = [row @ g for g, _ in inputs]
            row = row @ fa
        gamma = np.zeros((h, 3 * h))
        for col, (_, diag) in enumerate(inputs):
            blk = gamma[:, col * h:(col + 1) * h]
            blk[np.arange(h), np.arange(h)] = diag
            for d in range(1, h):             # Gamma_c[j, j-d] = -K_a F_a^(d-1) g_c
                idx = np.arange(d, h)
                blk[idx, idx - d] = markov[d - 1, col]
        self.samples = h
        self.phi = phi
        self.gamma = gamma
        self._q = np.zeros(3 * h)
        self._z = np.zeros(n + 1)
        self._steps = np.arange(1, h + 1, dtype=float)
        self._dtheta = None
        self._cos = self._sin = None          # (H, harmonics) cos/sin of h j dtheta
        self._c1 = self._s1 = None            # (H,) cos/sin of j dtheta
        self._periodic = None                 # Gamma_w, Gamma_v times the periodic terms (per speed)

    def set_speed(self, dtheta_rad: float, harmonics: int) -> None:
        """Angle step per sample (omega T_s) and the number of learned harmonics."""
        hh = np.arange(1, max(int(harmonics), 0) + 1, dtype=float)
        ph = np.outer(self._steps * float(dtheta_rad), hh)
        self._cos, self._sin = np.cos(ph), np.sin(ph)
        self._c1, self._s1 = np.cos(self._steps * dtheta_rad), np.sin(self._steps * dtheta_rad)
        self._dtheta = float(dtheta_rad)
        h = self.samples
        gw, gv, gr = self.gamma[:, :h], self.gamma[:, h:2 * h], self.gamma[:, 2 * h:]
        # [Phi | Gamma_w cos | -Gamma_w sin | Gamma_v cos | -Gamma_v sin | Gamma_w 1 | Gamma_v 1 | Gamma_r 1
        #  | -Gamma_w c1 | Gamma_w s1]: ``predict_periodic`` is one product with [z; phasors; constants; D]
        self._periodic = np.ascontiguousarray(np.hstack([
            self.phi, gw @ self._cos, -(gw @ self._sin), gv @ self._cos, -(gv @ self._sin),
            np.column_stack([gw.sum(axis=1), gv.sum(axis=1), gr.sum(axis=1), -(gw @ self._c1), gw @ self._s1])]))
        self._qp = np.zeros(self._periodic.shape[1])

    @property
    def dtheta_rad(self) -> float | None:
        return self._dtheta

    def future_angles_rad(self, theta_rad: float) -> np.ndarray:
        """theta_k + j omega T_s, j = 1..H (not wrapped)."""
        return theta_rad + self._steps * self._dtheta

    def periodic_v(self, p_re: np.ndarray, p_im: np.ndarray) -> np.ndarray:
        """sum_h Re(P_h e^(i h j dtheta)) for j = 1..H, with P_h = c_h e^(i h theta_k) (the learning
        term's phasors at sample k)."""
        return self._cos @ p_re - self._sin @ p_im

    def first_harmonic_v(self, d: complex) -> np.ndarray:
        """Re(D e^(i j dtheta)), j = 1..H (the thesis feedforward, eq. 7.23-7.24, at sample k + j)."""
        return d.real * self._c1 - d.imag * self._s1

    def predict(self, x1: np.ndarray, integral_um: float, w: np.ndarray, v: np.ndarray | None = None,
                r: np.ndarray | float = 0.0) -> np.ndarray:
        """u_1..u_H = Phi [x_1; i_1] + Gamma_w w + Gamma_v v + Gamma_r r (module docstring).

        ``x1``: x_e(k+1|k); ``integral_um``: i(k+1); ``w``, ``v``: (H,) or None (zero); ``r``: (H,) or
        a constant."""
        h, q, z = self.samples, self._q, self._z
        z[:-1] = x1
        z[-1] = integral_um
        q[:h] = w
        q[h:2 * h] = 0.0 if v is None else v
        q[2 * h:] = r
        return self.phi @ z + self.gamma @ q

    def predict_periodic(self, x1: np.ndarray, integral_um: float, learned: tuple, innovation: tuple,
                         w0: float, v0: float, r0: float, first_harmonic: complex | None = None) -> np.ndarray:
        """``predict`` for w, v and r made of constants and the periodic terms only (the learning's
        case), on the Gamma products precomputed per speed: two matrix-vector products a sample.

        ``learned``, ``innovation``: (Re, Im) phasors at sample k (``periodic_v``'s arguments) of
        u_L and of the expected innovation; w = w0 + u_L - Re(D e^(i j dtheta)) with D =
        ``first_harmonic``, v = v0 + the innovation's periodic part, r = r0."""
        q, n, nh = self._qp, self.phi.shape[1], self._cos.shape[1]
        q[:n - 1] = x1
        q[n - 1] = integral_um
        q[n:n + nh] = learned[0]
        q[n + nh:n + 2 * nh] = learned[1]
        q[n + 2 * nh:n + 3 * nh] = innovation[0]
        q[n + 3 * nh:n + 4 * nh] = innovation[1]
        d = first_harmonic if first_harmonic is not None else 0j
        q[-5:] = (w0, v0, r0, d.real, d.imag)
        return self._periodic @ q
