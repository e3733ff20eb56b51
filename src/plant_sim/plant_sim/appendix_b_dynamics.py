"""Appendix B's identified plant model (preset ``appendix-b``): ``AppendixBDynamics``.

The 4th-order discrete model of Appendix B exactly as printed (Ts = 1 ms, eq. 6.4): push-pull voltage [V]
in, front-bearing displacement [um] out, the same model on both axes.  It has no force input, so forces
enter as the thesis' equivalent disturbance voltage (eq. 7.24); the innovation e of eq. 6.4 enters through F.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import block_diag

from .spindle_dynamics import (APPENDIX_B_A, APPENDIX_B_B, APPENDIX_B_C, APPENDIX_B_F, APPENDIX_B_TS_S,
                               _finite_positive, _require, periodic_state)

__all__ = ["AppendixBDynamics"]


class AppendixBDynamics:
    """Appendix B's identified model (preset ``appendix-b``), eq. 6.4, Ts = 1 ms, both axes.

    x(k+1) = A x(k) + B (u(k) + u_d(k)) + F e(k),   y(k) = C x(k) + e(k).
    * u = push-pull drive [V]; the model already contains amplifier, actuator and the two-sample
      lag of the rig (C B ~ 0), so no extra lag or hysteresis is added by default.
    * The identified model has no force input.  Forces enter as the thesis' own equivalent
      disturbance voltage u_d = F / (k G) (eq. 7.24 with eq. 6.3; G = this model's DC gain,
      0.0751 um/V, k = 16 N/um), so a static force still gives F/k.  Forces are sampled at
      mid-period (rotating) or averaged over the period (impulses).
    * The horizontal axis is passive and "of the same structure": the same A, B, C, F.
    * e: white innovation with ``innovation_std_um`` (not given in the thesis; default 0).
      ``vertical_um`` is C x (ground truth), ``noise_vertical_um`` the e(k) added to the reading.
    """

    n_states = 8

    def __init__(self, control_period_s: float = APPENDIX_B_TS_S, innovation_std_um: float = 0.0,
                 stiffness_n_per_um: float = 16.0, rng: np.random.Generator | None = None,
                 force_substeps: int = 10):
        w = "AppendixBDynamics"
        _require(abs(control_period_s - APPENDIX_B_TS_S) < 1e-12, w, "control_period_s", control_period_s,
                 "0.001 s (Appendix B is identified at Ts = 1 ms, section 6.5.3)")
        _require(isinstance(innovation_std_um, (int, float)) and math.isfinite(innovation_std_um)
                 and innovation_std_um >= 0, w, "innovation_std_um", innovation_std_um, "a finite number >= 0")
        _finite_positive(w, "stiffness_n_per_um", stiffness_n_per_um)
        self.control_period_s = APPENDIX_B_TS_S
        self.force_substeps = int(force_substeps)
        self.input_switch_substep = 0
        self.innovation_std_um = float(innovation_std_um)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._noise = np.zeros(0)
        self._noise_i = 0
        a, b, c = APPENDIX_B_A, APPENDIX_B_B, APPENDIX_B_C
        self._dc = float(c @ np.linalg.solve(np.eye(4) - a, b))
        self._volt_per_n = 1.0 / (stiffness_n_per_um * self._dc)  # eq. 7.24: u_d = (F/k) / G
        self._m = np.zeros((8, 12))  # [x_v, x_h, drive_first, drive_second, cos0, sin0]
        self._m[:, :8] = block_diag(a, a)
        self._m[:4, 9] = b
        self._bv = np.concatenate([b, np.zeros(4)])
        self._bh = np.concatenate([np.zeros(4), b])
        self._fv = np.concatenate([APPENDIX_B_F, np.zeros(4)])
        self._fh = np.concatenate([np.zeros(4), APPENDIX_B_F])
        self._c = c
        self._omega = 0.0
        self._phasor = 0j
        self._buf = np.zeros(12)
        self._out = np.zeros(8)
        self.reset()

    def reset(self) -> None:
        self._buf[:] = 0.0
        self.vertical_um = self.horizontal_um = 0.0
        self.noise_vertical_um = self.noise_horizontal_um = 0.0

    def set_speed(self, omega_rad_s: float) -> None:
        self._omega = float(omega_rad_s)
        self.set_rotating_force(self._phasor)

    def set_rotating_force(self, phasor_n: complex) -> None:
        self._phasor = p = complex(phasor_n)
        half = 0.5 * self._omega * self.control_period_s
        ch, sh = math.cos(half), math.sin(half)
        rot = np.array([[ch, -sh], [sh, ch]])  # [cos, sin](theta0 + half) = rot @ [cos0, sin0]
        row_v = np.array([p.real, -p.imag]) @ rot
        row_h = -np.array([p.imag, p.real]) @ rot
        g = self._volt_per_n
        self._m[:, 10:12] = g * (np.outer(self._bv, row_v) + np.outer(self._bh, row_h))

    def settle_rotating(self, cos0: float, sin0: float) -> None:
        """Put the plant in the periodic steady state of the rotating force (no drive, no noise)."""
        z = periodic_state(self._m, 8, self._omega * self.control_period_s, cos0, sin0)
        self._buf[:8] = z
        self.vertical_um, self.horizontal_um = float(self._c @ z[:4]), float(self._c @ z[4:])

    def _normal(self) -> float:
        if self._noise_i >= self._noise.size:
            self._noise = self._rng.standard_normal(8192)
            self._noise_i = 0
        v = self._noise[self._noise_i]
        self._noise_i += 1
        return float(v)

    def step(self, drive_first_v, drive_second_v, cos0, sin0, force_v_n=None, force_h_n=None) -> None:
        buf, out = self._buf, self._out
        buf[8] = drive_first_v
        buf[9] = drive_second_v
        buf[10] = cos0
        buf[11] = sin0
        np.dot(self._m, buf, out=out)
        if force_v_n is not None:
            out += self._bv * (self._volt_per_n * float(np.mean(force_v_n)))
        if force_h_n is not None:
            out += self._bh * (self._volt_per_n * float(np.mean(force_h_n)))
        if self.innovation_std_um > 0:  # eq. 6.4: e drives the state through F and adds to y
            ev, eh = self.innovation_std_um * self._normal(), self.innovation_std_um * self._normal()
            self.noise_vertical_um, self.noise_horizontal_um = ev, eh
            out += self._fv * ev + self._fh * eh
        buf[:8] = out
        c = self._c
        self.vertical_um = float(c @ out[:4])
        self.horizontal_um = float(c @ out[4:])

    @property
    def state(self) -> np.ndarray:
        return self._buf[:8].copy()

    def dc_gain_um_per_v(self) -> float:
        return self._dc

    def poles_hz(self) -> np.ndarray:
        """Natural frequencies of the discrete poles, |ln(z)| / (2 pi Ts)."""
        z = np.linalg.eigvals(APPENDIX_B_A).astype(complex)
        return np.abs(np.log(z)) / (2 * np.pi * APPENDIX_B_TS_S)

    def resonance_hz(self) -> float:
        """Natural frequency of the least-damped complex pole pair."""
        z = np.linalg.eigvals(APPENDIX_B_A).astype(complex)
        z = z[np.abs(z.imag) > 1e-9]
        zi = z[np.argmax(np.abs(z))]
        return float(abs(np.log(zi)) / (2 * np.pi * APPENDIX_B_TS_S))

    def frequency_response_um_per_v(self, f_hz) -> np.ndarray:
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        zs = np.exp(2j * np.pi * f * APPENDIX_B_TS_S)
        eye = np.eye(4)
        return np.array([APPENDIX_B_C @ np.linalg.solve(z * eye - APPENDIX_B_A, APPENDIX_B_B) for z in zs])
