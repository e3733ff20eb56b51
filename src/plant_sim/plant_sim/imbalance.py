"""Disturbances on the spindle: residual imbalance/runout, added masses (eq. 6.3), cutting impulses.

Angle convention (eq. 7.23, y = X cos(theta - theta_a)): theta is the spindle angle measured
from the encoder index, and a mass's ``angle_rad`` is the spindle angle at which it points
straight up.  Its centrifugal force F = m e w^2 (eq. 6.3) is then, for the anticlockwise
rotation of eq. 3.16/3.18,
    F_v = F cos(theta - angle),  F_h = F cos(theta - angle + pi/2) = -F sin(theta - angle),
i.e. the complex phasor P = F e^{-i angle} with F_v = Re(P e^{i theta}), F_h = -Im(P e^{i theta}).
Vertical is positive up; horizontal is positive along the chapter-3 x axis (actuator axis A-C).

Residual imbalance (Table 6.2).  A pure mass imbalance gives an amplitude proportional to w^2,
i.e. 44x larger at 4000 rpm than at 600 rpm; Table 6.2 rises only from 0.31 to 0.42 um.  No
single imbalance mass reproduces it, so the residual is modelled as
    X(w) = r0 + (m e)_res w^2 / k
r0: a speed-independent once-per-revolution runout of the spindle axis at the front bearing
(bearing/journal eccentricity; a kinematic displacement, real motion that also reaches the
cutterhead as the thesis assumes in section 6.2), plus a small residual mass imbalance, both at
the same angle (assumption: the thesis gives no phase).  Least-squares fit to the "spindle +
cutterhead" column of Table 6.2 with k = 16 N/um: r0 = 0.330 um, (m e)_res = 8.9 g mm; the fit
is within 7.2 % at every speed (``fit_table_6_2``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .spindle_dynamics import _require

__all__ = ["ImbalanceMass", "ResidualImbalance", "CuttingForceConfig", "CuttingForce",
           "TABLE_6_2_WITH_CUTTERHEAD", "fit_table_6_2", "rotating_force_phasor_n", "omega_rad_s"]

# Table 6.2, spindle + 293 g cutterhead: (rpm, amplitude um)
TABLE_6_2_WITH_CUTTERHEAD = ((600, 0.31), (1000, 0.33), (1500, 0.36), (2000, 0.37), (3000, 0.39), (4000, 0.42))


def omega_rad_s(rpm: float) -> float:
    return 2.0 * math.pi * rpm / 60.0


def fit_table_6_2(stiffness_n_per_um: float = 16.0, table=TABLE_6_2_WITH_CUTTERHEAD):
    """Least-squares (runout_um, imbalance_g_mm) of X = r0 + m e w^2 / k over Table 6.2 (eq. 6.3)."""
    rpm = np.array([r for r, _ in table], dtype=float)
    x = np.array([a for _, a in table])
    w2 = (2 * np.pi * rpm / 60) ** 2
    m = np.c_[np.ones_like(w2), w2 / (stiffness_n_per_um * 1e6) * 1e6]  # um per (kg m)
    (r0, me_kg_m), *_ = np.linalg.lstsq(m, x, rcond=None)
    return float(r0), float(me_kg_m * 1e6)  # kg m -> g mm


_R0_UM, _ME_G_MM = fit_table_6_2()


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class ImbalanceMass:
    """A point mass ``mass_g`` at ``radius_mm`` pointing up at spindle angle ``angle_rad``.

    Thesis examples: 21 g at 35 mm = 735 g mm (section 8.1, Table 8.3); 116 g at 35 mm = 4060 g mm
    at 1.354 rad (section 7.4).
    """

    mass_g: float
    radius_mm: float
    angle_rad: float = 0.0

    def __post_init__(self):
        w = "ImbalanceMass"
        _require(_num(self.mass_g) and self.mass_g >= 0, w, "mass_g", self.mass_g, "a finite mass >= 0 g")
        _require(_num(self.radius_mm) and self.radius_mm > 0, w, "radius_mm", self.radius_mm,
                 "a finite radius > 0 mm")
        _require(_num(self.angle_rad), w, "angle_rad", self.angle_rad, "a finite angle in rad")

    @property
    def moment_g_mm(self) -> float:
        return self.mass_g * self.radius_mm

    def phasor_n(self, omega: float) -> complex:
        f = self.moment_g_mm * 1e-6 * omega**2  # eq. 6.3: F = m e w^2  (g mm = 1e-6 kg m)
        return f * complex(math.cos(self.angle_rad), -math.sin(self.angle_rad))


@dataclass(frozen=True)
class ResidualImbalance:
    """Residual runout + imbalance of the rig, calibrated to Table 6.2 (see module docstring)."""

    runout_um: float = _R0_UM
    imbalance_g_mm: float = _ME_G_MM
    angle_rad: float = 0.0

    def __post_init__(self):
        w = "ResidualImbalance"
        _require(_num(self.runout_um) and self.runout_um >= 0, w, "runout_um", self.runout_um, "a finite value >= 0 um")
        _require(_num(self.imbalance_g_mm) and self.imbalance_g_mm >= 0, w, "imbalance_g_mm", self.imbalance_g_mm,
                 "a finite value >= 0 g mm")
        _require(_num(self.angle_rad), w, "angle_rad", self.angle_rad, "a finite angle in rad")

    def phasor_n(self, omega: float) -> complex:
        f = self.imbalance_g_mm * 1e-6 * omega**2  # eq. 6.3
        return f * complex(math.cos(self.angle_rad), -math.sin(self.angle_rad))

    @property
    def runout_phasor_um(self) -> complex:
        """Kinematic axis runout R: v = Re(R e^{i theta}), h = -Im(R e^{i theta}) (same convention)."""
        return self.runout_um * complex(math.cos(self.angle_rad), -math.sin(self.angle_rad))


def rotating_force_phasor_n(masses, omega: float, residual: ResidualImbalance | None = None) -> complex:
    """Resultant rotating force phasor P [N] of all masses (vector sum, eq. 6.3)."""
    p = sum((m.phasor_n(omega) for m in masses), 0j)
    if residual is not None:
        p += residual.phasor_n(omega)
    return p


@dataclass(frozen=True)
class CuttingForceConfig:
    """Impulsive cutting force per knife engagement (section 2.1.1: 30 N to 1000 N).

    Each knife, when cutting is enabled, applies a half-sine force pulse of ``peak_force_n`` while
    it sweeps the contact arc phi = acos(1 - depth / R) that starts at its lowest point (the
    spindle angles of Tables 8.6/8.7 are the angles of each knife's lowest point, section 8.2).
    The pulse pushes the cutterhead up (away from the workpiece) with ``horizontal_fraction`` of
    it along the horizontal axis.  The force is applied at the front-bearing model like the
    imbalance (eq. 6.3 applies cutterhead forces with k directly).  Assumption: equal force for
    every knife, independent of chip thickness (the thesis gives no force model; section 3.2 leaves it to
    further work).
    """

    peak_force_n: float = 100.0
    depth_of_cut_mm: float = 1.0
    horizontal_fraction: float = 0.0

    def __post_init__(self):
        w = "CuttingForceConfig"
        _require(_num(self.peak_force_n) and 30 <= self.peak_force_n <= 1000, w, "peak_force_n", self.peak_force_n,
                 "30 <= value <= 1000 N (section 2.1.1)")
        _require(_num(self.depth_of_cut_mm) and 0 < self.depth_of_cut_mm <= 10, w, "depth_of_cut_mm",
                 self.depth_of_cut_mm, "0 < value <= 10 mm")
        _require(_num(self.horizontal_fraction) and -1 <= self.horizontal_fraction <= 1, w, "horizontal_fraction",
                 self.horizontal_fraction, "-1 <= value <= 1")


class CuttingForce:
    """Evaluates the knife-engagement pulses on the force sub-steps of one control period."""

    def __init__(self, config: CuttingForceConfig, knife_angles_rad, knife_radii_mm, substeps: int,
                 control_period_s: float):
        self.config = config
        self._angles = np.asarray(knife_angles_rad, dtype=float)[:, None]
        radii = np.asarray(knife_radii_mm, dtype=float)
        self._arc = np.arccos(1.0 - config.depth_of_cut_mm / radii)[:, None]  # contact arc [rad]
        self._t_mid = (np.arange(substeps) + 0.5) * (control_period_s / substeps)
        self._fv = np.zeros(substeps)
        self._fh = np.zeros(substeps)

    def forces(self, theta0_rad: float, omega: float):
        """(force_v_n, force_h_n) arrays over the period starting at spindle angle theta0."""
        theta = theta0_rad + omega * self._t_mid
        phase = np.mod(theta[None, :] - self._angles, 2 * np.pi)
        inside = phase < self._arc
        pulse = np.where(inside, np.sin(np.pi * np.minimum(phase / self._arc, 1.0)), 0.0).sum(axis=0)
        np.multiply(pulse, self.config.peak_force_n, out=self._fv)
        np.multiply(self._fv, self.config.horizontal_fraction, out=self._fh)
        return self._fv, self._fh
