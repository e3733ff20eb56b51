"""Knife-tip kinematics of a rotary planing cutterhead, for every knife pass at once.

Two models from chapter 3 of the thesis:

* ``cat``  - generalised circular arc theory (eq. 3.4-3.9): each pass is a circular arc whose
  centre is frozen for the whole pass (the workpiece "jumps" one pitch between knives and the
  vibration is a rectangular wave, Figures 3.3 and 3.4).  Only vertical vibration enters
  (eq. 3.8/3.9 have no horizontal term).
* ``ecat`` - extended circular arc theory (eq. 3.10-3.25): the true trochoid, i.e. the knife
  keeps rotating while the centre keeps feeding and vibrating (vertically and horizontally).

Written by hand because no maintained library models trochoidal knife-tip paths of a planing
cutterhead; the formulas are the thesis' own, rewritten so that one numpy call evaluates all
passes and also returns the derivatives that the exact cusp and lowest-point solvers need.

Frame and parametrisation
    x [mm] along the workpiece, in the direction the cutterhead centre moves relative to it;
    y [mm] upwards, measured from the bottom of the largest knife circle of a cutterhead at rest
    (so y stays small and keeps full precision).  Time t = ``t0_s`` is when knife 1 points along
    the negative x-axis (theta_o = pi, eq. 3.25) and starts its lower half-turn.  A pass (one knife
    in one revolution) is parametrised by s [s], the time from the instant the knife points
    straight down; s runs over [-T/4, T/4], the lower half-turn the thesis simulates.
    CAT centres are placed where the ECAT centre is at that instant (eq. 3.6 shifted by the
    constant v_f*T/4), so both models share one x frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import pi

import numpy as np


@dataclass(frozen=True)
class Vibration:
    """One sinusoidal cutterhead vibration component (eq. 3.15-3.18, 3.22-3.23).

    ``per_rev`` oscillations per revolution (0.5 = once every two revolutions, eq. 3.19-3.23);
    ``psi_rad`` places the imbalance relative to the positive vertical axis (eq. 3.16).
    The horizontal component lags 90 degrees (eq. 3.18) with ``horizontal_um`` amplitude
    (None: same as the vertical amplitude, as for a rotating imbalance).
    """

    amplitude_um: float
    per_rev: float = 1.0
    psi_rad: float = -pi / 2
    horizontal_um: float | None = None


@dataclass(frozen=True)
class Trajectory:
    """Sampled cutterhead-centre displacement, linearly interpolated (held constant outside)."""

    times_s: np.ndarray
    vertical_um: np.ndarray
    horizontal_um: np.ndarray


class CentreMotion:
    """Cutterhead-centre displacement b(t) (vertical) and c(t) (horizontal) in mm, with derivatives."""

    def __init__(self, rpm: float, vibrations: tuple[Vibration, ...] = (),
                 trajectory: Trajectory | None = None):
        omega_c = 2 * pi * rpm / 60
        self._sines = [
            (v.amplitude_um * 1e-3,
             (v.amplitude_um if v.horizontal_um is None else v.horizontal_um) * 1e-3,
             omega_c * v.per_rev,  # eq. 3.15
             v.psi_rad)
            for v in vibrations if v.amplitude_um != 0 or (v.horizontal_um or 0) != 0
        ]
        self._traj = None
        if trajectory is not None:
            t = np.asarray(trajectory.times_s, float)
            vert = np.asarray(trajectory.vertical_um, float) * 1e-3
            hor = np.asarray(trajectory.horizontal_um, float) * 1e-3
            dt = np.diff(t)
            # Segment slopes, padded with zeros so that the held ends have zero velocity.
            self._traj = (t, vert, hor,
                          np.concatenate(([0.0], np.diff(vert) / dt, [0.0])),
                          np.concatenate(([0.0], np.diff(hor) / dt, [0.0])))
        self.is_static = not self._sines and self._traj is None

    def at(self, t: np.ndarray):
        """b, c [mm]: vertical and horizontal displacement at times t."""
        b = c = 0.0
        for amp_v, amp_h, w, psi in self._sines:
            phase = w * t + psi
            b = b + amp_v * np.cos(phase)  # eq. 3.16 / 3.22 (global time absorbs alpha, eq. 3.21)
            c = c - amp_h * np.sin(phase)  # eq. 3.18 / 3.23: cos(phase + pi/2)
        if self._traj is not None:
            times, vert, hor, _, _ = self._traj
            b = b + np.interp(t, times, vert)
            c = c + np.interp(t, times, hor)
        return b, c

    def with_rates(self, t: np.ndarray):
        """b, db/dt, d2b/dt2, c, dc/dt [mm, mm/s, mm/s^2] at times t."""
        b = b1 = b2 = c = c1 = 0.0
        for amp_v, amp_h, w, psi in self._sines:
            phase = w * t + psi
            cos, sin = np.cos(phase), np.sin(phase)
            b = b + amp_v * cos
            b1 = b1 - (amp_v * w) * sin
            b2 = b2 - (amp_v * w * w) * cos
            c = c - amp_h * sin
            c1 = c1 - (amp_h * w) * cos
        if self._traj is not None:
            times, vert, hor, slope_v, slope_h = self._traj
            seg = np.searchsorted(times, t, side="right")
            b = b + np.interp(t, times, vert)
            b1 = b1 + slope_v[seg]
            c = c + np.interp(t, times, hor)
            c1 = c1 + slope_h[seg]
        return b, b1, b2, c, c1


class KnifePasses:
    """All knife passes of a simulation: pass k is knife k mod N in revolution k // N (0-based)."""

    def __init__(self, radii_mm, feed_mm_s: float, rpm: float, revs: int, model: str,
                 motion: CentreMotion, t0_s: float = 0.0, knife_angles_rad=None,
                 lead_revs: int = 0):
        if model not in ("cat", "ecat"):
            raise ValueError(f"model: got {model!r}; expected 'cat' or 'ecat'")
        radii = np.asarray(radii_mm, float)
        n_knives = radii.size
        self.model = model
        self.n_knives = n_knives
        self.omega = 2 * pi * rpm / 60  # omega_c [rad/s]
        self.period_s = 2 * pi / self.omega  # T
        self.feed = float(feed_mm_s)
        self.motion = motion
        if knife_angles_rad is None:
            angles = np.arange(n_knives) * (2 * pi / n_knives)  # eq. 3.7
        else:
            angles = np.asarray(knife_angles_rad, float)
        # Lead-in/lead-out revolutions (rev < 0 and rev >= revs) bound the first and last marks
        # as in continuous cutting.
        k = np.arange(-n_knives * lead_revs, n_knives * (revs + lead_revs))
        count = k.size
        self.revs = revs
        knife, rev = k % n_knives, k // n_knives
        # eq. 3.17a generalised: knife i enters at (i-1)*T_k (eq. 3.14) of revolution j, or at
        # its own angle behind knife 1; it points straight down a quarter turn later.
        t_bottom = t0_s + rev * self.period_s + angles[knife] / self.omega + self.period_s / 4
        # Passes in cutting order (the envelope relies on it; uneven angles may reorder them).
        order = np.argsort(t_bottom, kind="stable")
        self.knife, self.rev, self.t_bottom = knife[order], rev[order], t_bottom[order]
        self.radius = radii[self.knife]
        self.r_ref = float(radii.max())
        self.s_max = self.period_s / 4
        if model == "cat":
            # Rectangular-wave vibration (Fig. 3.4): the centre height a knife sees is held at its
            # value when that knife points down; for one oscillation per revolution and
            # psi = -pi/2 this is exactly eq. 3.8.
            self.held_b = motion.at(self.t_bottom)[0] + np.zeros(count)
            self.centre_x = self.feed * self.t_bottom  # eq. 3.6 (shifted by v_f*T/4)

    def __len__(self) -> int:
        return self.knife.size

    def position(self, idx, s):
        """Knife-tip x, y [mm] of passes ``idx`` at times-from-bottom ``s`` (broadcast)."""
        r = self.radius[idx]
        ws = self.omega * s
        if self.model == "cat":
            x = self.centre_x[idx] + r * np.sin(ws)  # eq. 3.9a
            y = self.held_b[idx] + (self.r_ref - r) + r * (1 - np.cos(ws))  # eq. 3.9b
            return x, y
        t = self.t_bottom[idx] + s
        if self.motion.is_static:
            return self.feed * t + r * np.sin(ws), (self.r_ref - r) + r * (1 - np.cos(ws))
        b, c = self.motion.at(t)
        x = self.feed * t + c + r * np.sin(ws)  # eq. 3.25a with a_ij = v_f t (eq. 3.19)
        y = b + (self.r_ref - r) + r * (1 - np.cos(ws))  # eq. 3.25b
        return x, y

    def position_and_slope(self, idx, s):
        """x, y, dx/ds, dy/ds, d2y/ds2 of passes ``idx`` at ``s``."""
        r = self.radius[idx]
        w = self.omega
        ws = w * s
        sin, cos = np.sin(ws), np.cos(ws)
        if self.model == "cat":
            x = self.centre_x[idx] + r * sin
            y = self.held_b[idx] + (self.r_ref - r) + r * (1 - cos)
            return x, y, r * w * cos, r * w * sin, r * w * w * cos
        t = self.t_bottom[idx] + s
        if self.motion.is_static:
            x = self.feed * t + r * sin
            y = (self.r_ref - r) + r * (1 - cos)
            return x, y, self.feed + r * w * cos, r * w * sin, r * w * w * cos
        b, b1, b2, c, c1 = self.motion.with_rates(t)
        x = self.feed * t + c + r * sin
        y = b + (self.r_ref - r) + r * (1 - cos)
        return x, y, self.feed + c1 + r * w * cos, b1 + r * w * sin, b2 + r * w * w * cos

    def sample(self, points: int, half_width_mm: float | None = None):
        """Sampled paths x, y [mm], shape (passes, points), over the lower half-turn or a window.

        ``half_width_mm`` limits each path to knife angles whose tip is within that horizontal
        distance of the centre (a window around the bottom, where the surface is formed).
        """
        if half_width_mm is None:
            s_half = np.full(len(self), self.s_max)
        else:
            s_half = np.arcsin(np.clip(half_width_mm / self.radius, 0.0, 1.0)) / self.omega
        u = np.linspace(-1.0, 1.0, points)
        s = s_half[:, None] * u[None, :]
        idx = np.arange(len(self))[:, None]
        return self.position(idx, s)
