"""Naive dense-sampling surface extraction: the baseline and the independent test oracle.

This is the thesis' own procedure taken literally: sample every knife-tip path (eq. 3.9 for
CAT, eq. 3.25 for ECAT, written out again here independently of ``knife_paths``), take the
lowest path at every point of a common x grid, and place each cusp where the lowest pass
changes, by intersecting the two paths' chords there (eq. 3.26).  It converges to the exact
surface as the sampling gets finer, but costs O(passes x grid) and needs very dense sampling
for 0.01 um accuracy - which is why ``ecat`` solves cusps exactly instead.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import asin, pi

import numpy as np


def thesis_paths(radii_mm, feed_mm_s, rpm, revs, vib_um=0.0, vib_per_rev=1.0,
                 psi_rad=-pi / 2, model="ecat", points=2001, half_width_mm=None, lead_revs=1):
    """Sampled knife-tip paths: x [mm] and y [um], one row per pass, ``points`` columns.

    Revolutions -lead_revs .. revs + lead_revs - 1 (as the simulator, which adds a lead-in and
    a lead-out revolution).  y is measured from the bottom of the largest knife circle; without
    ``half_width_mm`` each path spans the lower half-turn theta = pi..2*pi (eq. 3.25, t in
    [0, T/2]).
    """
    radii = np.asarray(radii_mm, float)
    n = radii.size
    omega = 2 * pi * rpm / 60  # omega_c
    period = 2 * pi / omega  # T
    pitch = feed_mm_s / (n * rpm / 60)  # eq. 3.1
    d = vib_um * 1e-3
    w_osc = omega * vib_per_rev  # eq. 3.15
    k = np.arange(-n * lead_revs, n * (revs + lead_revs))[:, None]
    i, j = k % n, k // n
    r = radii[i]
    if half_width_mm is None:
        t = np.linspace(0.0, period / 2, points)[None, :]  # local time of eq. 3.13
    else:
        half = np.array([asin(min(1.0, half_width_mm / ri)) for ri in radii])[i] / omega
        t = period / 4 + half * np.linspace(-1.0, 1.0, points)[None, :]
    t2 = i * period / n + j * period + t  # eq. 3.17a plus whole revolutions (eq. 3.21)
    theta = omega * t + pi  # theta_o = pi
    if model == "ecat":
        a = pitch * i + feed_mm_s * t + pitch * n * j  # eq. 3.19-3.20
        b = d * np.cos(w_osc * t2 + psi_rad)  # eq. 3.22
        c = d * np.cos(w_osc * t2 + psi_rad + pi / 2)  # eq. 3.23
        x = a + c + r * np.cos(theta)  # eq. 3.25a
        y = b + r * np.sin(theta)  # eq. 3.25b
    else:
        # eq. 3.8 generalised: the centre height held at its value when the knife points down
        # (for vib_per_rev = 1, psi = -pi/2 exactly d*cos((i-1)*gamma*d_rev)).
        t_down = i * period / n + j * period + period / 4
        b = d * np.cos(w_osc * t_down + psi_rad)
        x = pitch * k + feed_mm_s * period / 4 + r * np.cos(theta)  # eq. 3.9a in the ECAT frame
        y = b + r * np.sin(theta)  # eq. 3.9b
    return x, (y + radii.max()) * 1e3


@dataclass(frozen=True)
class DenseSurface:
    grid_mm: np.ndarray
    height_um: np.ndarray  # lowest path on the grid, above its own minimum inside the marks
    owner: np.ndarray  # pass index lowest at each grid point
    cusp_x_mm: np.ndarray  # cusps in order; cusp m separates pass_of_mark[m] and [m + 1]
    cusp_y_um: np.ndarray
    passes: np.ndarray  # pass owning each stretch between cusps (first/last stretch incomplete)

    def profile(self):
        """Grid points and cusps merged in order: x_mm, height_um (cusps keep corners sharp)."""
        x = np.concatenate((self.grid_mm, self.cusp_x_mm))
        order = np.argsort(x, kind="stable")
        return x[order], np.concatenate((self.height_um, self.cusp_y_um))[order]


def dense_surface(x_paths, y_paths, spacing_mm: float) -> DenseSurface:
    """Lower envelope of sampled paths on a uniform grid, with chord-intersection cusps."""
    lo = x_paths[:, 0].min()
    hi = x_paths[:, -1].max()
    grid = np.arange(lo, hi, spacing_mm)
    values = np.full((x_paths.shape[0], grid.size), np.inf)
    for k in range(x_paths.shape[0]):
        inside = (grid >= x_paths[k, 0]) & (grid <= x_paths[k, -1])
        values[k, inside] = np.interp(grid[inside], x_paths[k], y_paths[k])
    owner = np.argmin(values, axis=0)
    env = values[owner, np.arange(grid.size)]
    change = np.flatnonzero(owner[1:] != owner[:-1])
    a, b = owner[change], owner[change + 1]
    # Cusp: where the two chords (a and b between grid points g and g+1) cross (eq. 3.26).
    with np.errstate(invalid="ignore", divide="ignore"):
        fa = values[a, change] - values[b, change]
        fb = values[a, change + 1] - values[b, change + 1]
        frac = np.where(np.isfinite(fa) & np.isfinite(fb) & (fa != fb), fa / (fa - fb), 0.5)
    frac = np.clip(frac, 0.0, 1.0)
    cusp_x = grid[change] + frac * spacing_mm
    cusp_y = values[a, change] + frac * (values[a, change + 1] - values[a, change])
    passes = np.concatenate((owner[:1], b)) if change.size else owner[:1]
    return DenseSurface(grid, env, owner, cusp_x, cusp_y, passes)


def dense_marks(surface: DenseSurface):
    """Complete marks of a dense surface: pass, left, right, lowest x, lowest y, height [um]."""
    rows = []
    cx, cy = surface.cusp_x_mm, surface.cusp_y_um
    for m in range(1, cx.size):
        inside = (surface.grid_mm > cx[m - 1]) & (surface.grid_mm < cx[m])
        if inside.any():
            j = np.argmin(np.where(inside, surface.height_um, np.inf))
            low_x, low_y = surface.grid_mm[j], surface.height_um[j]
        else:
            low_x, low_y = 0.5 * (cx[m - 1] + cx[m]), min(cy[m - 1], cy[m])
        low_y = min(low_y, cy[m - 1], cy[m])
        rows.append((int(surface.passes[m]), cx[m - 1], cx[m], low_x, low_y,
                     0.5 * (cy[m - 1] + cy[m]) - low_y))
    return rows
