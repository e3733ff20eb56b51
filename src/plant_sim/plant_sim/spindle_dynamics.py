"""Linear plant dynamics of the active spindle: two models behind one interface.

Both are state-space objects advanced one control period per ``step`` call:

* ``RigDynamics`` (presets ``rig`` and ``family``): a physical model from chapter 6 (16 N/um
  support, 500 Hz mode, 0.133 um/V, 1424 Hz amplifier; optionally a second mode sharing the static
  compliance), integrated exactly (zero-order hold) on a <= 0.1 ms grid whose sub-steps are
  composed into one matrix per control period.
* ``AppendixBDynamics`` (preset ``appendix-b``): the identified 4th-order model of Appendix B exactly
  as printed (Ts = 1 ms, eq. 6.4), push-pull voltage [V] in, front-bearing displacement [um] out.

The drive is piecewise constant within a period (``drive_first_v`` then ``drive_second_v``), which is
how a fractional dead time enters; a driver that interpolates its set-points gives one drive per
sub-step instead (``step(..., drives_v)``). Rotating forces (imbalance, eq. 6.3, 3.16/3.18) are a phasor P with
F_v = Re(P e^{i theta}), F_h = -Im(P e^{i theta}), integrated exactly through an augmented harmonic
oscillator. SI units inside the rig model, micrometres at the interface (``PlantDynamics``).

The interface in full, the forcing derivation, the choice of each rig parameter (stiffness,
damping ratio 0.2, overhang ratio) and the second mode: ``docs/plant-model.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import block_diag, expm, solve_sylvester

__all__ = [
    "PlantConfigError", "RigParameters", "RigDynamics", "AppendixBDynamics", "PlantDynamics",
    "APPENDIX_B_A", "APPENDIX_B_B", "APPENDIX_B_C", "APPENDIX_B_F", "APPENDIX_B_TS_S",
]


class PlantConfigError(ValueError):
    """Invalid plant configuration or command; names where, what, the value and what is expected."""

    def __init__(self, where: str, what: str, value, expected: str):
        self.where, self.what, self.value, self.expected = where, what, value, expected
        super().__init__(f"{where}.{what} = {value!r}: expected {expected}")


def _require(cond: bool, where: str, what: str, value, expected: str) -> None:
    if not cond:
        raise PlantConfigError(where, what, value, expected)


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _finite_positive(where: str, what: str, value) -> None:
    _require(_number(value) and value > 0, where, what, value, "a finite number > 0")


# Appendix B, identified discrete model of the spindle with the 293 g cutterhead (section 6.5.4).
APPENDIX_B_TS_S = 1e-3  # section 6.5.3: 1 kHz identification sampling
APPENDIX_B_A = np.array([[0.11226, -0.86957, 0.086895, -0.00182],
                         [0.11021, -0.46907, -0.23771, 0.02389],
                         [0.83799, 0.13691, -0.31585, -0.41242],
                         [0.16978, -0.00895, 0.84689, -0.39016]])
APPENDIX_B_B = np.array([0.00064293, -0.0012282, 6.2384e-5, -0.0004514])
APPENDIX_B_C = np.array([61.513, 33.193, 2.8596, -0.19078])
APPENDIX_B_F = np.array([-0.0045174, -0.0092942, 0.013664, -0.012471])


@dataclass(frozen=True)
class RigParameters:
    """Physical parameters of one spindle axis at the front bearing (chapter 6).

    k = k_p + k_s = 14 + 2 = 16 N/um (section 6.2, as eq. 6.3 and Tables 8.3/8.4 use it); one lumped
    500 Hz mode with the 293 g cutterhead (section 6.1), modal mass k / (2 pi f)^2 = 1.62 kg; damping
    ratio 0.2 (not in the thesis: it reproduces Appendix B's 2.55 x resonant amplification); static gain
    0.133 um/V (Table 6.1); horizontal axis passive at 0 V (section 6.3); cutterhead 1.26 x the front
    bearing below the first mode (Table 6.1). Why each value: ``docs/plant-model.md``.

    Optional second mode (``second_mode_hz`` > 0, not on the rig): ``second_mode_share`` of the static
    compliance 1/k sits in mode 2 and 1 - share in mode 1, k_i = k / share_i, m_i = k_i / w_i^2, so the
    static gain and the static response to a force are unchanged (``modes``).
    """

    piezo_stiffness_n_per_um: float = 14.0
    hinge_stiffness_n_per_um: float = 2.0
    first_mode_hz: float = 500.0
    damping_ratio: float = 0.2
    static_gain_um_per_v: float = 0.133
    second_mode_hz: float = 0.0          # 0 = no second mode (the rig)
    second_mode_damping: float = 0.0     # damping ratio of mode 2; 0 without it
    second_mode_share: float = 0.0       # fraction of the static compliance in mode 2; 0 without it

    def __post_init__(self):
        w = "RigParameters"
        for name in ("piezo_stiffness_n_per_um", "hinge_stiffness_n_per_um", "first_mode_hz",
                     "static_gain_um_per_v"):
            _finite_positive(w, name, getattr(self, name))
        z = self.damping_ratio
        _require(isinstance(z, (int, float)) and math.isfinite(z) and 0 < z < 1, w, "damping_ratio", z,
                 "0 < damping_ratio < 1 (lightly damped mode, section 6.1)")
        f2, z2, s2 = self.second_mode_hz, self.second_mode_damping, self.second_mode_share
        _require(_number(f2) and (f2 == 0 or f2 > self.first_mode_hz), w, "second_mode_hz", f2,
                 f"0 (no second mode) or a finite value > first_mode_hz = {self.first_mode_hz:g} Hz")
        if f2 == 0:
            for name in ("second_mode_damping", "second_mode_share"):
                _require(getattr(self, name) == 0, w, name, getattr(self, name),
                         "0 when second_mode_hz = 0 (no second mode)")
        else:
            _require(_number(z2) and 0 < z2 < 1, w, "second_mode_damping", z2,
                     "0 < value < 1 (damping ratio of the second mode)")
            _require(_number(s2) and 0 < s2 < 1, w, "second_mode_share", s2,
                     "0 < value < 1 (fraction of the static compliance carried by the second mode)")

    @property
    def stiffness_n_per_m(self) -> float:
        return (self.piezo_stiffness_n_per_um + self.hinge_stiffness_n_per_um) * 1e6  # section 6.2

    @property
    def has_second_mode(self) -> bool:
        return self.second_mode_hz > 0

    def modes(self) -> tuple:
        """(stiffness [N/m], mass [kg], damping [N s/m]) of each mode, mode 1 first.

        Mode i carries share_i of the static compliance: k_i = k / share_i, m_i = k_i / w_i^2,
        c_i = 2 zeta_i sqrt(k_i m_i); sum_i 1/k_i = 1/k. One mode: k_1 = k exactly.
        """
        s2 = self.second_mode_share
        out = [self._mode(1.0 - s2, self.first_mode_hz, self.damping_ratio)]
        if self.has_second_mode:
            out.append(self._mode(s2, self.second_mode_hz, self.second_mode_damping))
        return tuple(out)

    def _mode(self, share: float, f_hz: float, zeta: float):
        k = self.stiffness_n_per_m if share == 1.0 else self.stiffness_n_per_m / share
        m = k / (2 * math.pi * f_hz) ** 2  # m = k / w_n^2
        return k, m, 2 * zeta * math.sqrt(k * m)

    @property
    def modal_mass_kg(self) -> float:
        """Mass of mode 1 (the only mode on the rig: k / (2 pi f)^2)."""
        return self.modes()[0][1]

    @property
    def damping_n_s_per_m(self) -> float:
        """Damping of mode 1."""
        return self.modes()[0][2]

    @property
    def free_stroke_m_per_v(self) -> float:
        # static x = k_p d u / k  =>  d = G k / k_p  (section 6.2, Table 6.1)
        return self.static_gain_um_per_v * 1e-6 * self.stiffness_n_per_m / (self.piezo_stiffness_n_per_um * 1e6)


class PlantDynamics(Protocol):
    control_period_s: float
    force_substeps: int
    input_switch_substep: int

    def reset(self) -> None: ...
    def set_speed(self, omega_rad_s: float) -> None: ...
    def set_rotating_force(self, phasor_n: complex) -> None: ...
    def settle_rotating(self, cos0: float, sin0: float) -> None: ...
    def step(self, drive_first_v: float, drive_second_v: float, cos0: float, sin0: float,
             force_v_n=None, force_h_n=None) -> None: ...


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


def _periodic_state(m: np.ndarray, n: int, dtheta: float, cos0: float, sin0: float) -> np.ndarray:
    """Steady state under the rotating force alone: z_k = Q [cos, sin]_k with Phi Q - Q Rot = -W."""
    phi, w = m[:, :n], m[:, -2:]
    c, s = math.cos(dtheta), math.sin(dtheta)
    rot = np.array([[c, -s], [s, c]])  # [cos, sin](theta + dtheta) = rot @ [cos, sin](theta)
    q = solve_sylvester(phi, -rot, -w)
    return q @ np.array([cos0, sin0])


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
        z = _periodic_state(self._m, n, self._omega * self.control_period_s, cos0, sin0)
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
        z = _periodic_state(self._m, 8, self._omega * self.control_period_s, cos0, sin0)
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
