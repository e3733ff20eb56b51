"""Design functions of the control law: the speed-dependent learning design and its stability check.

One function (or class) per design step, like python-control's ``statefbk``:

* ``SpeedDesign``: what depends on the LQG gains *and* the spindle speed - the harmonics below
  the Nyquist frequency, the closed-loop response T_h (model + LQG, eq. 7.22) from the learning
  voltage to the probe at each harmonic, the reference advance by the lag (section 8.2), the
  learning step and the inter-sample kernel.
* ``learning_spectral_radius``: stability of model + LQG + harmonic learning; the learning step
  is halved until this is below 1 with the plant gain at 1x, 0.7x and 1.4x.
* ``measured_lag_s``: the model's lag, time to 50 % of its step response (section 6.3: ~2 ms).
"""
from __future__ import annotations

import numpy as np
from planer_tools.machine_facts import TWO_PI

from .controller_config import ControllerConfig
from .disturbance import harmonic_count
from .inter_sample import InterSampleModel
from .lqg import LqgGains, closed_loop_matrices
from .plant_model import StateSpaceModel

__all__ = ["SpeedDesign", "learning_spectral_radius", "measured_lag_s"]



class SpeedDesign:
    """Everything that depends on the gains *and* the spindle speed.

    Parameters
    ----------
    gains : LqgGains
        The LQG design (model inside).
    cfg : ControllerConfig
        control_period_s, max_harmonics, learning_nyquist_fraction, learning, learning_gain.
    rpm : float
        Spindle speed.
    lag_s : float
        Reference advance (section 8.2).
    inter_sample : InterSampleModel, optional
        For the inter-sample kernel (``kernel``, ``kernel_rows``); None = no kernel.
    alias_taps : ndarray, optional
        Alias FIR of the hold: the learning then sees the baseband output.

    Attributes: harmonics, closed_loop_response (T_h, h = 1..H), advance_rad, learning_step,
    learning_stable, kernel_taus_s, kernel.
    """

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


def learning_spectral_radius(gains: LqgGains, dtheta_rad: float, closed_loop_response: np.ndarray, mu: float,
                             plant_gain: float = 1.0, alias_taps: np.ndarray | None = None) -> float:
    """Spectral radius of model + LQG + harmonic learning (one resonator per harmonic).

    In rotating coordinates w_h = c_h e^{i h theta} the learning is time-invariant:
    w_h(k+1) = e^{i h dtheta} (w_h(k) + kappa_h e(k)), u_L = sum Re w_h, e = -y.

    Parameters
    ----------
    gains : LqgGains
        The LQG design.
    dtheta_rad : float
        Rotation per sample, omega Ts.
    closed_loop_response : ndarray of complex
        T_h, h = 1..H (``SpeedDesign.closed_loop_response``).
    mu : float
        Learning step per sample.
    plant_gain : float
        Scales the plant's input (not the estimator's model): robustness to a gain error.
    alias_taps : ndarray, optional
        Alias FIR of the hold (learning on the baseband output).

    Returns
    -------
    float
        max |eigenvalue|; below 1 = stable.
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
    """The model's lag: time for its step response to reach 50 % of the final value (section 6.3: ~2 ms).

    Parameters
    ----------
    model : StateSpaceModel

    Returns
    -------
    float
        Lag [s], a whole number of sample periods; 0 if 50 % is not reached within 200 samples.
    """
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
