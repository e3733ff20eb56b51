"""The command horizon: the voltages the controller would command for the next H samples if no
measurement arrived, in closed form.

Without measurements the current estimator's update is skipped (x_e(k|k) = x_e(k)), the
integrator holds (eq. 7.8 needs y) and the learning holds its coefficients, so eq. 7.22b and the
estimator's time update (eq. 7.19) run forward as

    u_j     = -K_x x_j + w_j                     j = 1..H   (sample k + j)
    x_{j+1} = A x_j + B u_j = F x_j + B w_j      F = A - B K_x

where w_j is everything the controller knows ahead from the encoder angle and speed:
-K_i i + K_r r_ff(theta_j) + u_L(theta_j) - u_d(theta_j), theta_j = theta_k + j omega T_s.
Stacked, u = Phi x_1 + Gamma w with Phi[j] = -K_x F^(j-1) and the lower-triangular Toeplitz
Gamma[j, m] = -K_x F^(j-m-1) B (m < j), Gamma[j, j] = 1: both precomputed per gain design, so a
sample costs two small matrix-vector products.  The periodic terms at the H future angles come
from precomputed e^(i h j omega T_s) (per speed): one complex product per harmonic set.  Choice:
the prediction is linear; the controller clamps it to the rated range afterwards and the driver
slew-limits it as it applies it (docs/controller/horizon.md).
"""
from __future__ import annotations

import numpy as np

__all__ = ["HorizonPredictor"]


class HorizonPredictor:
    """Closed-form H-step prediction of the compensator's voltage (see module docstring).

    Parameters
    ----------
    a, b : ndarray
        The model's state matrix (n, n) and input vector (n,) or (n, 1).
    kx : ndarray
        State-feedback gain (n,).
    samples : int
        H, the number of future samples predicted (>= 1).
    """

    def __init__(self, a, b, kx, samples: int):
        a = np.atleast_2d(np.asarray(a, dtype=float))
        b = np.asarray(b, dtype=float).reshape(-1)
        kx = np.asarray(kx, dtype=float).reshape(-1)
        h = int(samples)
        if h < 1:
            raise ValueError(f"HorizonPredictor: samples = {samples!r}: expected >= 1")
        n = a.shape[0]
        f = a - np.outer(b, kx)
        phi = np.empty((h, n))
        row = -kx.copy()                  # -K_x F^(j-1), j = 1
        markov = np.empty(h)              # -K_x F^(j-1) B, j = 1..H
        for j in range(h):
            phi[j] = row
            markov[j] = row @ b
            row = row @ f
        gamma = np.eye(h)
        for d in range(1, h):             # Gamma[j, j-d] = -K_x F^(d-1) B
            idx = np.arange(d, h)
            gamma[idx, idx - d] = markov[d - 1]
        self.samples = h
        self.phi = phi
        self.gamma = gamma
        self._steps = np.arange(1, h + 1, dtype=float)
        self._dtheta = None
        self._cos = self._sin = None          # (H, harmonics) cos/sin of h j dtheta
        self._c1 = self._s1 = None            # (H,) cos/sin of j dtheta

    def set_speed(self, dtheta_rad: float, harmonics: int) -> None:
        """Angle step per sample (omega T_s) and the number of learned harmonics."""
        hh = np.arange(1, max(int(harmonics), 0) + 1, dtype=float)
        ph = np.outer(self._steps * float(dtheta_rad), hh)
        self._cos, self._sin = np.cos(ph), np.sin(ph)
        self._c1, self._s1 = np.cos(self._steps * dtheta_rad), np.sin(self._steps * dtheta_rad)
        self._dtheta = float(dtheta_rad)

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

    def predict(self, x1: np.ndarray, w: np.ndarray) -> np.ndarray:
        """u_1..u_H = Phi x_1 + Gamma w."""
        return self.phi @ x1 + self.gamma @ w
