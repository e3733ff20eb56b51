"""The rig's physical plant model (presets ``rig`` and ``family``): ``RigDynamics``.

Chapter 6's spindle (``RigParameters``: 16 N/um support, 500 Hz mode, 0.133 um/V, 1424 Hz amplifier;
optionally a second mode) integrated exactly (zero-order hold) on a <= 0.1 ms grid whose sub-steps are
composed into one matrix per control period, so a period costs one small matrix-vector product and is
identical to stepping every sub-step.  The drive is piecewise constant within a period
(``drive_first_v`` then ``drive_second_v``), which is how a fractional dead time enters; a driver that
interpolates its set-points gives one drive per sub-step instead (``step(..., drives_v)``).  Rotating forces
are integrated exactly through an augmented harmonic oscillator, its response cached per speed.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .spindle_dynamics import RigParameters, _finite_positive, _require, periodic_state

__all__ = ["RigDynamics"]


def _zoh(a: np.ndarray, b: np.ndarray, t: float):
    """Exact ZOH discretisation over t: (Phi, Gamma) from one augmented matrix exponential."""
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a * t, b * t
    e = expm(aug)
    return e[:n, :n], e[:n, n:]


# [F_v, F_h] = fmap @ [cos theta, sin theta] for P = 1 and P = i (F_h = -Im(P e^{i theta}))
_BASIS_FORCE = (np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([[0.0, -1.0], [-1.0, 0.0]]))


class _HarmonicCache:
    """Per-speed response to unit rotating forces, so a new rpm costs one expm pair, once."""

    def __init__(self, builder):
        self._builder, self._cache = builder, {}

    def get(self, omega: float):
        key = round(float(omega), 9)
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = self._builder(key)
        return self._cache[key]



class RigDynamics:
    """Physical two-axis model of the rig (preset ``rig``), exact ZOH sub-steps of <= 0.1 ms.

    States z = [a, x_v, v_v, x_h, v_h] (+ [x2_v, v2_v, x2_h, v2_h] with a second mode): a = amplifier
    output [V] (first-order lag with ``amplifier_time_constant_s``, section 6.5.3: 1424 Hz measured
    bandwidth), x/v = modal displacement [m] / velocity [m/s] of the vertical and horizontal axes,
    for each mode i (``RigParameters.modes``):
        m_i x_v'' + c_i x_v' + k_i x_v = k_p d a + F_v,    m_i x_h'' + c_i x_h' + k_i x_h = F_h;
    the front-bearing displacement is the sum over the modes (one mode: the 5 states above).
    """

    def __init__(self, params: RigParameters, control_period_s: float, integration_step_s: float,
                 amplifier_time_constant_s: float, input_switch_substep: int = 0):
        w = "RigDynamics"
        _finite_positive(w, "control_period_s", control_period_s)
        _finite_positive(w, "integration_step_s", integration_step_s)
        _require(integration_step_s <= 1e-4 + 1e-15, w, "integration_step_s", integration_step_s,
                 "<= 1e-4 s (internal integration at >= 10 kHz)")
        n_sub = round(control_period_s / integration_step_s)
        _require(n_sub >= 1 and abs(n_sub * integration_step_s - control_period_s) < 1e-9, w,
                 "control_period_s", control_period_s,
                 f"an integer multiple of integration_step_s={integration_step_s}")
        _require(isinstance(amplifier_time_constant_s, (int, float)) and amplifier_time_constant_s >= 0, w,
                 "amplifier_time_constant_s", amplifier_time_constant_s, ">= 0")
        _require(isinstance(input_switch_substep, int) and 0 <= input_switch_substep < n_sub, w,
                 "input_switch_substep", input_switch_substep, f"0 <= value < {n_sub}")
        self.params = params
        self.control_period_s = float(control_period_s)
        self.integration_step_s = float(integration_step_s)
        self.force_substeps = n_sub
        self.input_switch_substep = input_switch_substep
        self.amplifier_time_constant_s = float(amplifier_time_constant_s)

        modes = params.modes()
        self.n_states = n = 1 + 4 * len(modes)
        self._two_modes = len(modes) == 2
        kd = params.piezo_stiffness_n_per_um * 1e6 * params.free_stroke_m_per_v  # actuator force per V
        a = np.zeros((n, n))
        bu = np.zeros((n, 1))
        e_f = np.zeros((n, 2))
        tau = self.amplifier_time_constant_s
        if tau > 0:
            a[0, 0], bu[0, 0] = -1.0 / tau, 1.0 / tau
        for i, (k, m, c) in enumerate(modes):      # mode i: [x_v, v_v, x_h, v_h] at 1 + 4 i
            xv, vv, xh, vh = 1 + 4 * i, 2 + 4 * i, 3 + 4 * i, 4 + 4 * i
            a[xv, vv] = a[xh, vh] = 1.0
            a[vv, xv] = a[vh, xh] = -k / m
            a[vv, vv] = a[vh, vh] = -c / m
            if tau > 0:
                a[vv, 0] = kd / m
            else:  # no amplifier lag: the drive acts directly (state a unused)
                bu[vv, 0] = kd / m
            e_f[vv, 0] = e_f[vh, 1] = 1.0 / m
        self._a, self._bu, self._ef = a, bu, e_f
        self._modes, self._kd = modes, kd

        h, t = self.integration_step_s, self.control_period_s
        r = input_switch_substep
        phi = expm(a * t)
        phi_tail, gam_tail = _zoh(a, bu, (n_sub - r) * h)
        _, gam_head = _zoh(a, bu, r * h) if r else (None, np.zeros((n, 1)))
        # one matrix for [z, drive_first, drive_second, cos0, sin0]
        self._m = np.zeros((n, n + 4))
        self._m[:, :n] = phi
        self._m[:, n] = (phi_tail @ gam_head)[:, 0]
        self._m[:, n + 1] = gam_tail[:, 0]
        # states at the end of every sub-step j = 1..n_sub: [z, drives] part and the responses to a unit
        # force held during sub-step i < j (cutting impulses); the period end is j = n_sub
        phi_h, gam_f = _zoh(a, e_f, h)
        _, gam_h = _zoh(a, bu, h)
        phi_h_pows, gam = [np.eye(n)], [np.zeros((n, 1))]     # Phi(h)^j and Gamma(j h) = sum_i<j Phi(h)^i Gamma(h)
        for _ in range(n_sub):
            gam.append(gam[-1] + phi_h_pows[-1] @ gam_h)
            phi_h_pows.append(phi_h_pows[-1] @ phi_h)
        self._sub_m = np.zeros((n_sub, n, n + 4))
        self._sub_gv = np.zeros((n_sub, n, n_sub))
        self._sub_gh = np.zeros((n_sub, n, n_sub))
        for j in range(1, n_sub + 1):
            self._sub_m[j - 1, :, :n] = phi_h_pows[j]
            if j <= r:
                self._sub_m[j - 1, :, n] = gam[j][:, 0]
            else:
                self._sub_m[j - 1, :, n] = (phi_h_pows[j - r] @ gam_head)[:, 0]
                self._sub_m[j - 1, :, n + 1] = gam[j - r][:, 0]
            for i in range(j):
                g_ij = phi_h_pows[j - 1 - i] @ gam_f
                self._sub_gv[j - 1, :, i] = g_ij[:, 0]
                self._sub_gh[j - 1, :, i] = g_ij[:, 1]
        # per-sub-step drives (a driver that interpolates its set-points, ``machine.HOLDS``): the state
        # after sub-step i from drive v_j held over sub-step j <= i is Phi(h)^(i - j) Gamma(h) v_j
        self._sub_in = np.zeros((n_sub, n, n_sub))
        for i in range(n_sub):
            for j in range(i + 1):
                self._sub_in[i, :, j] = (phi_h_pows[i - j] @ gam_h)[:, 0]
        self._m_in = np.ascontiguousarray(self._sub_in[-1])
        self._sub_in_flat = self._sub_in.reshape(n_sub * n, n_sub)
        self._g_force_v = np.ascontiguousarray(self._sub_gv[-1])
        self._g_force_h = np.ascontiguousarray(self._sub_gh[-1])
        self._sub_flat = self._sub_m.reshape(n_sub * n, n + 4)
        self._sub_harm = _HarmonicCache(self._sub_harmonic_basis)
        self._harm = _HarmonicCache(self._harmonic_basis)
        self._omega = 0.0
        self._basis = self._harm.get(0.0)
        self._sub_basis = self._sub_harm.get(0.0)
        self._phasor = 0j
        self._buf = np.zeros(n + 4)
        self._out = np.zeros(n)
        self.reset()

    def _harmonic_basis(self, omega: float):
        """Response over one period to the rotating force of P = 1 and of P = i (n x 2 each)."""
        a, ef, t, n = self._a, self._ef, self.control_period_s, self.n_states
        osc = np.array([[0.0, -omega], [omega, 0.0]])  # d/dt [cos, sin] of theta = omega t
        out = []
        for fmap in _BASIS_FORCE:
            aug = np.zeros((n + 2, n + 2))
            aug[:n, :n], aug[:n, n:], aug[n:, n:] = a, ef @ fmap, osc
            out.append(expm(aug * t)[:n, n:])
        return out

    def _sub_harmonic_basis(self, omega: float):
        """Response at the end of each sub-step to the rotating force of P = 1 and of P = i."""
        a, ef, h, n = self._a, self._ef, self.integration_step_s, self.n_states
        osc = np.array([[0.0, -omega], [omega, 0.0]])
        out = []
        for fmap in _BASIS_FORCE:
            aug = np.zeros((n + 2, n + 2))
            aug[:n, :n], aug[:n, n:], aug[n:, n:] = a, ef @ fmap, osc
            e_h = expm(aug * h)
            e, w = np.eye(n + 2), np.zeros((self.force_substeps, n, 2))
            for j in range(self.force_substeps):
                e = e @ e_h
                w[j] = e[:n, n:]
            out.append(w)
        return out

    def reset(self) -> None:
        self._buf[:] = 0.0
        self.vertical_um = self.horizontal_um = 0.0
        self.noise_vertical_um = self.noise_horizontal_um = 0.0

    def set_speed(self, omega_rad_s: float) -> None:
        self._omega = float(omega_rad_s)
        self._basis = self._harm.get(omega_rad_s)
        self._sub_basis = self._sub_harm.get(omega_rad_s)
        self.set_rotating_force(self._phasor)

    def _set_outputs(self, z: np.ndarray) -> None:
        if self._two_modes:   # front bearing = sum of the modal displacements
            self.vertical_um = float(z[1] + z[5]) * 1e6
            self.horizontal_um = float(z[3] + z[7]) * 1e6
        else:
            self.vertical_um = float(z[1]) * 1e6
            self.horizontal_um = float(z[3]) * 1e6

    def settle_rotating(self, cos0: float, sin0: float) -> None:
        """Put the plant in the periodic steady state of the rotating force (no drive, no transient)."""
        n = self.n_states
        z = periodic_state(self._m, n, self._omega * self.control_period_s, cos0, sin0)
        self._buf[:n] = z
        self._set_outputs(z)

    def set_rotating_force(self, phasor_n: complex) -> None:
        self._phasor = complex(phasor_n)
        n = self.n_states
        w1, w2 = self._basis
        self._m[:, n + 2:n + 4] = self._phasor.real * w1 + self._phasor.imag * w2
        s1, s2 = self._sub_basis
        self._sub_m[:, :, n + 2:n + 4] = self._phasor.real * s1 + self._phasor.imag * s2

    def step(self, drive_first_v, drive_second_v, cos0, sin0, force_v_n=None, force_h_n=None,
             substeps_um=None, drives_v=None) -> None:
        """One control period.  ``substeps_um``: an (n_sub, 2) array to receive the front-bearing
        (vertical, horizontal) displacement [um] at the end of every integration sub-step.
        ``drives_v``: an (n_sub,) array of the drive held over each sub-step, in place of the two
        pieces ``drive_first_v`` / ``drive_second_v`` (which are then ignored)."""
        buf, out, n = self._buf, self._out, self.n_states
        per_sub = drives_v is not None
        buf[n] = 0.0 if per_sub else drive_first_v
        buf[n + 1] = 0.0 if per_sub else drive_second_v
        buf[n + 2] = cos0
        buf[n + 3] = sin0
        if substeps_um is not None:
            z = (self._sub_flat @ buf).reshape(-1, n)
            if per_sub:
                z += (self._sub_in_flat @ drives_v).reshape(-1, n)
            if force_v_n is not None:
                z += self._sub_gv @ np.asarray(force_v_n, dtype=float)
            if force_h_n is not None:
                z += self._sub_gh @ np.asarray(force_h_n, dtype=float)
            if self._two_modes:
                np.add(z[:, 1], z[:, 5], out=substeps_um[:, 0])
                np.add(z[:, 3], z[:, 7], out=substeps_um[:, 1])
                substeps_um *= 1e6
            else:
                substeps_um[:, 0] = z[:, 1] * 1e6
                substeps_um[:, 1] = z[:, 3] * 1e6
        np.dot(self._m, buf, out=out)
        if per_sub:
            out += self._m_in @ drives_v
        if force_v_n is not None:
            out += self._g_force_v @ force_v_n
        if force_h_n is not None:
            out += self._g_force_h @ force_h_n
        buf[:n] = out
        self._set_outputs(out)

    @property
    def state(self) -> np.ndarray:
        return self._buf[:self.n_states].copy()

    # --- analysis helpers (tests, documentation) ---
    def dc_gain_um_per_v(self) -> float:
        """Static drive-to-front-bearing gain: sum_i k_p d / k_i = k_p d / k for any split of the modes."""
        return self.params.static_gain_um_per_v

    def resonance_hz(self) -> float:
        """Natural frequency of mode 1 (the mode carrying most of the static compliance)."""
        return self.params.first_mode_hz

    def mode_frequencies_hz(self) -> tuple:
        """Natural frequency of every mode, mode 1 first."""
        p = self.params
        return (p.first_mode_hz, p.second_mode_hz) if self._two_modes else (p.first_mode_hz,)

    def frequency_response_um_per_v(self, f_hz) -> np.ndarray:
        """Continuous drive-to-vertical FRF (amplifier + modes, no dead time)."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        kd, tau = self._kd, self.amplifier_time_constant_s
        if not self._two_modes:
            k, m, c = self._modes[0]
            return 1e6 * kd / (m * s**2 + c * s + k) / (1 + tau * s)
        mech = sum(1.0 / (m * s**2 + c * s + k) for k, m, c in self._modes)
        return 1e6 * kd * mech / (1 + tau * s)
