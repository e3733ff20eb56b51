"""Cuttermarks found in a measured profile, per-knife run-out and the vibration fit.

Beyond the thesis (section 5.1 only says "the difference between the minima of the
cuttermarks will reveal the knife run outs"):

* Marks (a ``CutterMarks`` with its ``slot`` column filled): the profile's mark-scale minima (lowest
  points) and the maxima (cusps) between them.
  A mark's knife is its slot along the workpiece, round((x - x_first) / pitch) mod N, counted
  from the first complete mark of the profile (a profile cannot say which knife is "knife 1").
* Run-out from minima: a knife standing proud by delta cuts delta deeper, so its marks' lowest
  points are delta lower.  ``runouts_um[k]`` = (highest mean lowest point over the knives) -
  (knife k's mean lowest point): 0 for the knife that cuts shallowest, positive for proud
  knives, None for a knife whose marks are all removed by the others.
* Run-out from widths (needs the radius): with circular marks of effective radius
  R_e = R (1 + v_f / (R omega))^2 (the trochoid's radius of curvature at its lowest point),
  mark k is wider than the pitch p by R_e (2 delta_k - delta_(k-1) - delta_(k+1)) / p; solved
  over the N knives (a circulant system fixed up to a constant, which the minimum sets to 0).
* Vibration fit: the lowest points sample the cutterhead height b(t) at t = x / v_f
  (eq. 3.25 at the knife's lowest point).  A sinusoid of m oscillations per revolution is fitted
  to them by least squares; missing marks (section 5.3) are simply missing samples.  For an
  integer m the sinusoid depends only on the knife slot, so it cannot be told from run-out;
  for m = 1/2 the knife offsets are fitted jointly and the run-outs exclude the vibration.
"""
from __future__ import annotations

import math
import numpy as np
from planer_tools.cuttermark_table import CutterMarks
from planer_tools.surface_stats import has_own_trough

from .emd import alternating_extrema

__all__ = ["CutterMarks", "find_marks", "visible_slots", "fit_vibration", "mark_phase", "runouts_from_minima_um",
           "runouts_from_widths_um"]


def visible_slots(marks: CutterMarks) -> int:
    """Knife slots with a mark of their own, as ``planer_tools.surface_stats.has_own_trough`` counts them."""
    return int(np.unique(marks.slot[has_own_trough(marks.left_um, marks.right_um, marks.bottom_um)]).size)


def find_marks(x_mm, height_um, knives: int, pitch_mm: float, min_prominence_um: float) -> CutterMarks:
    """Complete marks (a cusp on each side of a lowest point) of a uniformly sampled profile.

    Fills the ``slot`` column (module docstring); ``knife`` stays -1: a profile alone cannot say which
    knife is which (``conditioning.knife_of_slot`` maps slots to knives).
    """
    x = np.asarray(x_mm, float)
    z = np.asarray(height_um, float)
    maxima, minima = alternating_extrema(z, min_prominence_um)
    xs, bottoms, widths, heights, lefts, rights, left_x, right_x = [], [], [], [], [], [], [], []
    for i in minima.tolist():
        left = maxima[maxima < i]
        right = maxima[maxima > i]
        if left.size == 0 or right.size == 0:
            continue
        lo, hi = left[-1], right[0]
        xs.append(x[i])
        bottoms.append(z[i])
        widths.append(x[hi] - x[lo])
        heights.append(0.5 * (z[lo] + z[hi]) - z[i])
        lefts.append(z[lo])
        rights.append(z[hi])
        left_x.append(x[lo])
        right_x.append(x[hi])
    xs = np.asarray(xs, float)
    slot = (np.rint((xs - xs[0]) / pitch_mm).astype(int) % knives) if xs.size else np.zeros(0, int)
    return CutterMarks.build(xs, widths, heights, left_x, right_x, lefts, rights, bottoms, slot=slot,
                             knife_count=int(knives), pitch_mm=float(pitch_mm))


def mark_phase(marks: CutterMarks, per_rev: float, feed_mm_s: float, rpm: float) -> np.ndarray:
    """Vibration phase at each lowest point, from its mark index (knives cut at whole pitches).

    The index round((x - x_first) / p) is used rather than x itself: a lowest point on a flat,
    rough bottom is located to a fraction of the pitch only, and at the Nyquist rate that
    jitter would make the cos/sin columns ill-conditioned.
    """
    if len(marks) == 0:
        return np.zeros(0)
    index = np.rint((marks.x_mm - marks.x_mm[0]) / marks.pitch_mm)
    x_nominal = marks.x_mm[0] + index * marks.pitch_mm
    revs = x_nominal / feed_mm_s * rpm / 60.0  # t / T at each lowest point
    return 2 * math.pi * per_rev * revs


def _is_integer(per_rev: float) -> bool:
    return abs(per_rev - round(per_rev)) < 1e-9


def fit_vibration(marks: CutterMarks, per_rev: float, feed_mm_s: float, rpm: float,
                  knife_offsets: bool = False):
    """(amplitude_um, rms residual_um, knife offsets_um or None) of the sinusoid fit.

    The model is a constant plus the sinusoid; with ``knife_offsets`` (only meaningful for a
    non-integer ``per_rev``) one offset per knife replaces the constant.  A rate that folds to
    zero at N samples per revolution is invisible: amplitude 0.
    """
    n = len(marks)
    if n < 4:
        return 0.0, float("nan"), None
    folded = abs(per_rev - marks.knife_count * round(per_rev / marks.knife_count))
    if folded < 1e-9:
        return 0.0, float(np.std(marks.bottom_um)), None
    phase = mark_phase(marks, per_rev, feed_mm_s, rpm)
    columns = [np.cos(phase), np.sin(phase)]
    joint = knife_offsets and not _is_integer(per_rev) and visible_slots(marks) > 1
    if joint:
        slots = np.unique(marks.slot)
        columns += [(marks.slot == s).astype(float) for s in slots]
    else:
        columns.append(np.ones(n))
    design = np.column_stack(columns)
    coef, *_ = np.linalg.lstsq(design, marks.bottom_um, rcond=1e-9)
    residual = marks.bottom_um - design @ coef
    dof = max(n - np.linalg.matrix_rank(design), 1)
    amplitude = float(math.hypot(coef[0], coef[1]))
    offsets = None
    if joint:
        offsets = np.full(marks.knife_count, np.nan)
        offsets[slots] = coef[2:]
    return amplitude, float(math.sqrt(residual @ residual / dof)), offsets


def runouts_from_minima_um(marks: CutterMarks, offsets_um=None) -> list[float | None]:
    """Per-knife run-out (see the module docstring); ``offsets_um`` replaces the mean minima."""
    if offsets_um is None:
        level = np.full(marks.knife_count, np.nan)
        for s in range(marks.knife_count):
            sel = marks.slot == s
            if sel.any():
                level[s] = marks.bottom_um[sel].mean()
    else:
        level = np.asarray(offsets_um, float)
    if not np.isfinite(level).any():
        return [None] * marks.knife_count
    top = np.nanmax(level)
    return [None if not math.isfinite(v) else round(float(top - v), 4) for v in level]


def runouts_from_widths_um(marks: CutterMarks, radius_mm: float, feed_mm_s: float,
                           rpm: float) -> list[float] | None:
    """Per-knife run-out from the mark widths; None unless every knife leaves marks."""
    n = marks.knife_count
    if visible_slots(marks) < n or n < 2:
        return None
    width = np.array([marks.width_mm[marks.slot == s].mean() for s in range(n)])
    omega = 2 * math.pi * rpm / 60.0
    r_eff = radius_mm * (1 + feed_mm_s / (radius_mm * omega)) ** 2
    p = marks.pitch_mm
    lap = 2 * np.eye(n) - np.roll(np.eye(n), 1, axis=1) - np.roll(np.eye(n), -1, axis=1)
    rhs = (width - width.mean()) * p / r_eff  # mm; the mean width equals the pitch
    delta, *_ = np.linalg.lstsq(lap, rhs, rcond=None)
    delta_um = delta * 1e3
    return [round(float(v - delta_um.min()), 4) for v in delta_um]
