"""Linear plant dynamics of the active spindle: the interface its two models share, and their parameters.

Both models are state-space objects advanced one control period per ``step`` call (``PlantDynamics``):

* ``rig_dynamics.RigDynamics`` (presets ``rig`` and ``family``): a physical model from chapter 6, its
  parameters ``RigParameters`` (16 N/um support, 500 Hz mode, 0.133 um/V; optionally a second mode sharing
  the static compliance).
* ``appendix_b_dynamics.AppendixBDynamics`` (preset ``appendix-b``): the identified 4th-order model of
  Appendix B exactly as printed (``APPENDIX_B_*``, Ts = 1 ms, eq. 6.4).

Rotating forces (imbalance, eq. 6.3, 3.16/3.18) are a phasor P with F_v = Re(P e^{i theta}),
F_h = -Im(P e^{i theta}); both models settle to its periodic steady state the same way (``periodic_state``).
A bad parameter or command is a ``PlantConfigError`` naming where, what, the value and what is expected
(``_require``, which the other plant modules use too).  SI units inside the rig model, micrometres at the
interface.

The interface in full, the forcing derivation, the choice of each rig parameter (stiffness,
damping ratio 0.2, overhang ratio) and the second mode: ``docs/plant-model.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import solve_sylvester

__all__ = [
    "PlantConfigError", "RigParameters", "PlantDynamics", "periodic_state",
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


def periodic_state(m: np.ndarray, n: int, dtheta: float, cos0: float, sin0: float) -> np.ndarray:
    """Steady state under the rotating force alone: z_k = Q [cos, sin]_k with Phi Q - Q Rot = -W."""
    phi, w = m[:, :n], m[:, -2:]
    c, s = math.cos(dtheta), math.sin(dtheta)
    rot = np.array([[c, -s], [s, c]])  # [cos, sin](theta + dtheta) = rot @ [cos, sin](theta)
    q = solve_sylvester(phi, -rot, -w)
    return q @ np.array([cos0, sin0])
