"""Cuttermarks and the surface profile from the lower envelope (sections 3.5-3.6).

Convention (the one that reproduces Tables 3.1, 3.2 and 3.4): a mark is the stretch of
surface cut by one knife pass between the two cusps that bound it; its width is the distance
between those cusps; its height is the mean of the two cusp heights above the mark's lowest
point.  Only complete marks (a cusp on both sides) are reported, and the profile spans exactly
those marks, from the first cusp to the last.

Depth of cut (eq. 3.27): the uncut workpiece surface lies ``depth_of_cut_um`` above the deepest
point; where a path is above it the knife is in the air and the surface keeps that level.  A
mark then ends where its path meets that level (a flat land separates it from its neighbour)
and a pass whose lowest point is above it leaves no mark.

Written by hand for the same reason as the envelope: no library knows knife-mark geometry.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planer_tools.cuttermark_table import CutterMarks

from .envelope import Envelope
from .knife_paths import KnifePasses

_LOWEST_POINT_STEPS = 4
_LEVEL_STEPS = 40
_RESAMPLE_STEPS = 3

def _lowest_points(passes: KnifePasses, idx, s_lo, s_hi):
    """Lowest point of each pass within [s_lo, s_hi] (Newton on dy/ds = 0): s and curvature.

    The curvature d2y/dx2 there sets the profile sampling density.
    """
    s = np.zeros(idx.size)
    for _ in range(_LOWEST_POINT_STEPS):
        _, _, dx, dy, d2y = passes.position_and_slope(idx, s)
        step = dy / d2y
        s = s - step
        if np.abs(step).max(initial=0) * passes.omega < 1e-13:
            break
    return np.clip(s, s_lo, s_hi), np.abs(d2y) / (dx * dx)


def _level_crossing(passes: KnifePasses, idx, s_below, s_above, level_mm):
    """Parameter where each path reaches ``level_mm`` between s_below and s_above.

    Safeguarded Newton: the bracket is kept and bisection used whenever a step would leave it.
    """
    below, above = s_below.copy(), s_above.copy()
    s = 0.5 * (below + above)
    for _ in range(_LEVEL_STEPS):
        _, y, _, dy, _ = passes.position_and_slope(idx, s)
        f = y - level_mm
        high = f > 0
        above = np.where(high, s, above)
        below = np.where(high, below, s)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = s - f / dy
        inside = (step - below) * (step - above) < 0
        s = np.where(inside, step, 0.5 * (below + above))
        if np.abs(f).max(initial=0) < 1e-12:
            break
    return s


@dataclass(frozen=True)
class ProfileGeometry:
    """Exact description of a profile: which pass cuts where, for exact resampling.

    Marks are the intervals [left_mm, right_mm] of pass ``idx`` between parameters
    [s_lo, s_hi]; between marks lies uncut surface at ``level_mm`` (depth of cut) or nothing.
    """

    passes: KnifePasses
    idx: np.ndarray
    left_mm: np.ndarray
    right_mm: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    deepest_mm: float
    level_mm: float | None

    def heights_um(self, x) -> np.ndarray:
        """Surface height [um above the deepest point] at positions x [mm] (NaN outside)."""
        x = np.asarray(x, float)
        out = np.full(x.shape, np.nan)
        if self.idx.size == 0:
            return out
        m = np.clip(np.searchsorted(self.right_mm, x), 0, self.idx.size - 1)
        inside = (x >= self.left_mm[m]) & (x <= self.right_mm[m])
        if self.level_mm is not None:
            covered = (x >= self.left_mm[0]) & (x <= self.right_mm[-1])
            out[covered & ~inside] = (self.level_mm - self.deepest_mm) * 1e3
        mi, xi = m[inside], x[inside]
        idx = self.idx[mi]
        span = self.right_mm[mi] - self.left_mm[mi]
        frac = np.divide(xi - self.left_mm[mi], span, out=np.zeros_like(xi), where=span > 0)
        s = self.s_lo[mi] + frac * (self.s_hi[mi] - self.s_lo[mi])
        for _ in range(_RESAMPLE_STEPS):  # Newton on x(s) = x; x(s) is nearly linear
            xs, _, dx, _, _ = self.passes.position_and_slope(idx, s)
            s = s - (xs - xi) / dx
        y = self.passes.position(idx, s)[1]
        if self.level_mm is not None:
            y = np.minimum(y, self.level_mm)
        out[inside] = np.maximum(y - self.deepest_mm, 0.0) * 1e3
        return out


def points_for_tolerance(widths_mm, curvature_per_mm, tolerance_um: float) -> int:
    """Samples per mark so that straight lines between them stay within the tolerance.

    A chord of length l on a curve of curvature k deviates by l^2 k / 8 (the sagitta).
    """
    worst = float(np.max(widths_mm ** 2 * curvature_per_mm))
    chords = np.sqrt(worst / (8 * tolerance_um * 1e-3)) * 1.25  # 25 % margin for varying curvature
    return int(min(max(np.ceil(chords) + 1, 3), 4096))


def extract(passes: KnifePasses, env: Envelope, points_per_mark: int | None,
            tolerance_um: float, depth_of_cut_um: float | None = None):
    """Marks (``CutterMarks``, knives and turns 0-based), profile (x_mm, height_um) and its ProfileGeometry."""
    vis = env.visible
    cx, cy = env.cusp_x_mm, env.cusp_y_mm
    # Complete marks: visible passes of the requested revolutions with a finite cusp on both
    # sides, not bounded by the first or last simulated pass (whose own visibility is unknown).
    inner = np.arange(2, vis.size - 2)
    if inner.size:
        rev = passes.rev[vis[inner]]
        inner = inner[np.isfinite(cx[inner - 1]) & np.isfinite(cx[inner])
                      & (rev >= 0) & (rev < passes.revs)]
    if inner.size == 0:
        empty = np.empty(0)
        geometry = ProfileGeometry(passes, np.empty(0, int), empty, empty, empty, empty, 0.0, None)
        return CutterMarks.empty(), empty, empty, geometry
    idx = vis[inner]
    s_lo = env.s_on_right[inner - 1]
    s_hi = env.s_on_left[inner]
    s_low, curvature = _lowest_points(passes, idx, s_lo, s_hi)
    x_low, y_low = passes.position(idx, s_low)
    left_y, right_y = cy[inner - 1], cy[inner]
    left_x, right_x = cx[inner - 1], cx[inner]
    # A mark whose path bottom is hidden has its lowest point at a cusp: take the cusp itself.
    at_left = (s_low <= s_lo) | (left_y < y_low)
    at_right = (s_low >= s_hi) | (right_y < y_low)
    if at_left.any() or at_right.any():
        x_low = np.where(at_left, left_x, np.where(at_right, right_x, x_low))
        y_low = np.where(at_left, left_y, np.where(at_right, right_y, y_low))
    # Guard against a path with two minima inside one mark (strong, fast vibration): a coarse
    # look along the mark must not find anything lower than the refined stationary point.
    u = np.linspace(0.0, 1.0, 9)
    s_look = s_lo[:, None] + (s_hi - s_lo)[:, None] * u[None, :]
    x_look, y_look = passes.position(idx[:, None], s_look)
    j = np.argmin(y_look, axis=1)
    rows = np.arange(idx.size)
    lower = y_look[rows, j] < y_low - 1e-9  # more than rounding: a second minimum
    if lower.any():
        s_low = np.where(lower, s_look[rows, j], s_low)
        x_low = np.where(lower, x_look[rows, j], x_low)
        y_low = np.where(lower, y_look[rows, j], y_low)
    deepest = float(y_low.min())
    first_x, last_x = left_x[0], right_x[-1]
    first_y, last_y = left_y[0], right_y[-1]
    level = None
    if depth_of_cut_um is not None:
        level = deepest + depth_of_cut_um * 1e-3
        if max(left_y.max(), right_y.max()) <= level:  # eq. 3.27: no effect unless d_c < H
            level = None
    if level is not None:
        keep = y_low < level  # a pass entirely above the uncut surface cuts nothing
        idx, s_lo, s_hi, s_low = idx[keep], s_lo[keep], s_hi[keep], s_low[keep]
        x_low, y_low, curvature = x_low[keep], y_low[keep], curvature[keep]
        left_x, right_x, left_y, right_y = left_x[keep], right_x[keep], left_y[keep], right_y[keep]
        cut_l, cut_r = left_y > level, right_y > level
        if cut_l.any():
            s_lo = s_lo.copy()
            s_lo[cut_l] = _level_crossing(passes, idx[cut_l], s_low[cut_l], s_lo[cut_l], level)
        if cut_r.any():
            s_hi = s_hi.copy()
            s_hi[cut_r] = _level_crossing(passes, idx[cut_r], s_low[cut_r], s_hi[cut_r], level)
        left_y = np.where(cut_l, level, left_y)
        right_y = np.where(cut_r, level, right_y)
    # Profile: samples of each mark between its bounds (rows); bounds pinned to exact values.
    if points_per_mark is None:
        points_per_mark = points_for_tolerance(right_x - left_x, curvature, tolerance_um)
    u = np.linspace(0.0, 1.0, max(points_per_mark, 3) - 1)
    s_grid = s_lo[:, None] + (s_hi - s_lo)[:, None] * u[None, :]
    # Each row also gets the mark's exact lowest point (or, if that is a bound, a filler point
    # half-way along the first chord), so the profile reaches its true bottoms.
    span = s_hi - s_lo
    at = np.divide(s_low - s_lo, span, out=np.zeros_like(span), where=span > 0) * (u.size - 1)
    interior = np.abs(at - np.round(at)) > 1e-9  # not on a bound or an existing sample
    extra = np.where(interior, s_low, s_lo + (s_hi - s_lo) * (0.5 * u[1]))
    s_grid = np.sort(np.concatenate((s_grid, extra[:, None]), axis=1), axis=1)
    xs, ys = passes.position(idx[:, None], s_grid)
    if level is None:
        xs[:, 0], ys[:, 0], xs[:, -1], ys[:, -1] = left_x, left_y, right_x, right_y
        # Drop the duplicated cusp at the start of every mark after the first.
        x_prof = np.concatenate((xs[:1, 0], xs[:, 1:].ravel()))
        y_prof = np.concatenate((ys[:1, 0], ys[:, 1:].ravel()))
    else:
        # Cut edges where the path meets the uncut level; untouched bounds stay exact cusps.
        left_x = np.where(cut_l, xs[:, 0], left_x)
        right_x = np.where(cut_r, xs[:, -1], right_x)
        xs[:, 0], xs[:, -1] = left_x, right_x
        ys[:, 0], ys[:, -1] = left_y, right_y
        # Flat lands of uncut surface join the marks; the profile still spans first to last cusp.
        x_prof = np.concatenate(([first_x], xs.ravel(), [last_x]))
        y_prof = np.concatenate(([min(first_y, level)], np.minimum(ys, level).ravel(),
                                 [min(last_y, level)]))
        distinct = np.concatenate(([True], np.diff(x_prof) > 1e-12))
        if not distinct[-1] and distinct.size > 2:  # keep the exact end, drop its near-twin
            distinct[-2:] = (False, True)
        x_prof, y_prof = x_prof[distinct], y_prof[distinct]
    to_um = 1e3
    marks = CutterMarks.build(
        x_mm=x_low,
        width_mm=right_x - left_x,
        height_um=(0.5 * (left_y + right_y) - y_low) * to_um,
        left_mm=left_x,
        right_mm=right_x,
        left_um=(left_y - deepest) * to_um,
        right_um=(right_y - deepest) * to_um,
        bottom_um=(y_low - deepest) * to_um,
        knife=passes.knife[idx],
        revolution=passes.rev[idx],
    )
    geometry = ProfileGeometry(passes, idx, left_x, right_x, s_lo, s_hi, deepest, level)
    # Samples can undercut the refined lowest point by rounding only: clamp that away.
    return marks, x_prof, np.maximum(y_prof - deepest, 0.0) * to_um, geometry
