"""Cuttermarks of a measured (sampled) profile, their absolute scale, eq. 8.2 and R_max.

Convention: the same as ``plant_sim.cuttermarks`` (the one that reproduces Tables 3.1-3.4):
a mark is the stretch between the two cusps that bound it, its width is the distance between
those cusps and its height is the mean of the two cusp heights above the mark's lowest point;
only complete marks (a cusp on both sides) count.  ``plant_sim.cuttermarks.extract`` cannot be
reused: it needs the knife passes and their exact envelope (``ProfileGeometry``), which a
camera profile does not have.  So marks are found here from samples: cusps are the prominent
local maxima; each mark's arc is fitted by a parabola over its middle part (away from the
cusps that blur and pixel size round off), and every cusp is refined to the intersection of
its two neighbouring arcs, the lowest point to the arc's vertex.

Absolute scale.  Near its lowest point an ECAT knife path (eq. 3.25) has the radius of
curvature R_c = (R w + v)^2 / (R w^2) = R (1 + v / (w R))^2; fitting the measured arcs' curvature
to 1 / R_c gives the height scale of a profile whose heights are only relative (section 4.7).

Pure numpy/scipy, no ROS.
"""
from __future__ import annotations

import math
import numpy as np
from scipy.signal import find_peaks

from planer_tools.cuttermark_table import CutterMarks
from planer_tools.surface_stats import rmax, width_sd_mm  # eq. 8.2, R_max (shared with the plant)
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV, TWO_PI

__all__ = ["CutterMarks", "extract_marks", "curvature_radius_mm", "height_scale",
           "width_sd_mm", "rmax", "attribute_marks", "find_cusps", "marks_as_dicts",
           "knife_bottom_angles_from_counts", "dominant_period_mm"]


def dominant_period_mm(x_mm, heights, lo_mm: float = 0.3) -> float:
    """Strongest spatial period of a profile (Hann-windowed spectrum), between lo_mm and L/3."""
    h = np.asarray(heights, np.float64)
    dx = float(x_mm[1] - x_mm[0])
    n = h.size
    spec = np.abs(np.fft.rfft((h - h.mean()) * np.hanning(n)))
    freq = np.fft.rfftfreq(n, dx)
    ok = (freq > 3.0 / (n * dx)) & (freq < 1.0 / lo_mm)
    if not ok.any():
        return n * dx
    return float(1.0 / freq[ok][np.argmax(spec[ok])])


def _fit_arc(x, h):
    """Least-squares parabola h = a (x - x0)^2 + b (x - x0) + c about x0 = mean(x)."""
    return _fit_arcs(x, h, [(0, x.size - 1)])[0]


def _fit_arcs(x, h, spans):
    """``_fit_arc`` for many index spans [a0, a1] at once (normal equations, batched)."""
    a0 = np.array([s[0] for s in spans], int)
    a1 = np.array([s[1] for s in spans], int)
    n = a1 - a0 + 1
    width = int(n.max())
    idx = a0[:, None] + np.arange(width)[None, :]
    mask = np.arange(width)[None, :] < n[:, None]
    idx = np.where(mask, idx, a0[:, None])
    xs, hs = x[idx], h[idx]
    w = mask.astype(np.float64)
    x0 = (xs * w).sum(axis=1) / n
    t = (xs - x0[:, None]) * w
    t2 = t * t
    m = np.empty((len(spans), 3, 3))
    s0, s1, s2 = n.astype(np.float64), t.sum(1), t2.sum(1)
    s3, s4 = (t2 * t).sum(1), (t2 * t2).sum(1)
    m[:, 0] = np.stack([s4, s3, s2], 1)
    m[:, 1] = np.stack([s3, s2, s1], 1)
    m[:, 2] = np.stack([s2, s1, s0], 1)
    hw = hs * w
    rhs = np.stack([(t2 * hw).sum(1), (t * hw).sum(1), hw.sum(1)], 1)
    coef = np.linalg.solve(m, rhs[..., None])[..., 0]
    return [(float(x0[k]), float(coef[k, 0]), float(coef[k, 1]), float(coef[k, 2]))
            for k in range(len(spans))]


def _arc_at(arc, x):
    x0, a, b, c = arc
    t = np.asarray(x) - x0
    return (a * t + b) * t + c


def _intersect(left, right, guess, halfwidth):
    """x where two arcs meet, nearest to ``guess`` within +-halfwidth (None if they don't)."""
    # Both arcs in the frame of the guess: a t^2 + b t + c.
    def coeffs(arc):
        x0, a, b, c = arc
        d = guess - x0
        return a, 2 * a * d + b, (a * d + b) * d + c
    al, bl, cl = coeffs(left)
    ar, br, cr = coeffs(right)
    qa, qb, qc = al - ar, bl - br, cl - cr
    if abs(qa) < 1e-15:
        roots = [] if abs(qb) < 1e-15 else [-qc / qb]
    else:
        disc = qb * qb - 4 * qa * qc
        if disc < 0:
            return None
        s = math.sqrt(disc)
        roots = [(-qb - s) / (2 * qa), (-qb + s) / (2 * qa)]
    roots = [r for r in roots if abs(r) <= halfwidth]
    if not roots:
        return None
    return guess + min(roots, key=abs)


def find_cusps(x_mm, heights, *, min_spacing_mm: float | None = None,
               min_jump: float | None = None) -> np.ndarray:
    """Indices of the cusps of a profile made of concave-up arcs.

    Within an arc the slope rises steadily (curvature 1 / R_c); at a cusp it drops at once.
    So cusps are where the slope falls by more than noise and than a tenth of the typical
    drop, whether or not they are local maxima (a short mark on the flank of a long one has
    cusps that are not).  ``min_jump`` is in slope units (height units per mm).
    """
    x = np.asarray(x_mm, np.float64)
    h = np.asarray(heights, np.float64)
    dx = float(x[1] - x[0])
    slope = np.diff(h) / dx  # slope between samples i and i + 1, at x_i + dx/2
    k = 2
    n = slope.size
    if n < 2 * k + 4:
        return np.empty(0, int)
    ramp = float(np.median(np.diff(slope)))  # steady rise of the slope inside arcs
    # Drop across sample i+1: mean slope after minus mean slope before, minus the steady rise.
    c = np.concatenate(([0.0], np.cumsum(slope)))
    i = np.arange(k, n - k + 1)
    before = (c[i] - c[i - k]) / k
    after = (c[i + k] - c[i]) / k
    drop = before - after + k * ramp  # > 0 at a cusp (index i is the cusp sample)
    resid = np.diff(slope) - ramp
    noise = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    big = np.percentile(drop, 99.0) if drop.size else 0.0
    thr = min_jump if min_jump is not None else max(8.0 * noise, 0.1 * big)
    distance = max(3, int(round((min_spacing_mm or 0.0) / dx)))
    peaks, _ = find_peaks(drop, height=thr, distance=distance)
    return (i[peaks]).astype(int)


def extract_marks(x_mm, heights, *, pitch_mm: float | None = None,
                  min_jump: float | None = None, fit_fraction: float = 0.6,
                  refine: bool = True) -> CutterMarks:
    """Complete cuttermarks of a uniformly sampled profile (module docstring).

    ``pitch_mm`` (e.g. v / (N n)) only bounds the closest cusp spacing (a fifth of it);
    ``min_jump`` is passed to ``find_cusps``.  Heights (the ``_um`` columns, ``curvature_um_per_mm2``)
    are in the units of ``heights``: um for a scaled profile, else rescaled by the caller
    (``CutterMarks.rescaled_heights``).  Knives are unknown (-1) until ``attribute_marks``.
    """
    x = np.asarray(x_mm, np.float64)
    h = np.asarray(heights, np.float64)
    if x.size < 16 or h.shape != x.shape:
        return CutterMarks.empty()
    dx = float(x[1] - x[0])
    peaks = find_cusps(x, h, min_spacing_mm=0.2 * pitch_mm if pitch_mm else None,
                       min_jump=min_jump)
    if peaks.size < 2:
        return CutterMarks.empty()
    # Arcs: between consecutive cusps (marks) plus partial arcs before the first and after
    # the last cusp (only to refine those cusps).
    f0 = (1.0 - fit_fraction) / 2.0
    bounds = np.concatenate(([0], peaks, [x.size - 1]))
    spans, keep = [], []
    width = int(np.median(np.diff(peaks)))
    for k in range(bounds.size - 1):
        i0, i1 = int(bounds[k]), int(bounds[k + 1])
        span = i1 - i0
        if k == 0 or k == bounds.size - 2:  # partial: trim only at its cusp side
            trim = int(round(f0 * width))
            a0, a1 = (i0, i1 - trim) if k == 0 else (i0 + trim, i1)
        else:
            trim = int(round(f0 * span))
            a0, a1 = i0 + trim, i1 - trim
        if a1 - a0 + 1 >= 5:
            spans.append((a0, a1))
            keep.append(k)
    arcs = [None] * (bounds.size - 1)
    if spans:
        for k, arc in zip(keep, _fit_arcs(x, h, spans)):
            arcs[k] = arc
    # Cusps: data peak refined to the meeting point of the neighbouring arcs.
    cusp_x = x[peaks].copy()
    cusp_h = h[peaks].copy()
    if refine:
        for c in range(peaks.size):
            left, right = arcs[c], arcs[c + 1]
            if left is None or right is None:
                continue
            gaps = [g for g in (peaks[c] - bounds[c], bounds[c + 2] - peaks[c]) if g > 0]
            half = 0.3 * min(gaps) * dx
            xc = _intersect(left, right, float(x[peaks[c]]), half)
            if xc is not None:
                cusp_x[c] = xc
                cusp_h[c] = float(_arc_at(left, xc))
    out = {k: [] for k in ("x", "w", "h", "l", "r", "lh", "rh", "b", "k", "v")}
    for m in range(peaks.size - 1):
        arc = arcs[m + 1]
        xl, xr = cusp_x[m], cusp_x[m + 1]
        hl, hr = cusp_h[m], cusp_h[m + 1]
        seg = slice(peaks[m], peaks[m + 1] + 1)
        if arc is not None and arc[1] > 0:
            x0, a, b, c = arc
            xv = x0 - b / (2 * a)
            if xl <= xv <= xr:
                xb, hb = xv, float(_arc_at(arc, xv))
            else:  # the arc's bottom is hidden: the lowest point is at a cusp (as in ECAT)
                xb, hb = (xl, hl) if hl < hr else (xr, hr)
            curv, vert = 2 * a, xv
        else:
            i = int(np.argmin(h[seg])) + peaks[m]
            xb, hb, curv = float(x[i]), float(h[i]), float("nan")
            vert = xb
        out["x"].append(xb)
        out["w"].append(xr - xl)
        out["h"].append(0.5 * (hl + hr) - hb)
        out["l"].append(xl)
        out["r"].append(xr)
        out["lh"].append(hl)
        out["rh"].append(hr)
        out["b"].append(hb)
        out["k"].append(curv)
        out["v"].append(vert)
    a = {k: np.asarray(v, np.float64) for k, v in out.items()}
    return CutterMarks.build(a["x"], a["w"], a["h"], a["l"], a["r"], a["lh"], a["rh"], a["b"],
                             vertex_mm=a["v"], curvature_um_per_mm2=a["k"])


def curvature_radius_mm(radius_mm: float, feed_mm_s: float | None = None,
                        rpm: float | None = None) -> float:
    """Radius of curvature of an ECAT mark at its lowest point: R (1 + v / (w R))^2.

    From eq. 3.25 (x = v t + R sin ws, y = R (1 - cos ws)) at s = 0.  Without feed and speed
    the circular-arc value R (eq. 3.2's circle) is returned; v / (w R) is 1-4 % on the rig.
    """
    r = float(radius_mm)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"radius_mm: got {radius_mm!r}; expected a finite radius > 0 mm")
    if feed_mm_s is None or rpm is None:
        return r
    omega = 2 * math.pi * float(rpm) / 60.0
    return r * (1.0 + float(feed_mm_s) / (omega * r)) ** 2


def height_scale(marks: CutterMarks, radius_mm, feed_mm_s=None, rpm=None,
                 knife=None) -> tuple[float, float]:
    """Factor that turns the profile's heights into um, from the marks' curvature.

    ``radius_mm``: one radius, or one per knife with ``knife`` (0-based per mark).  Returns
    (scale, relative spread of the per-mark estimates: median absolute deviation / median);
    NaN if no mark has a usable curvature.
    """
    curv = np.asarray(marks.curvature_um_per_mm2, np.float64)
    if np.ndim(radius_mm) == 0:
        radii = np.full(curv.size, float(radius_mm))
    else:
        r = np.asarray(radius_mm, np.float64)
        kn = np.asarray(knife if knife is not None else np.zeros(curv.size, int))
        radii = np.where(kn >= 0, r[np.clip(kn, 0, r.size - 1)], np.mean(r))
    rc = np.array([curvature_radius_mm(r, feed_mm_s, rpm) for r in radii])
    true_um_per_mm2 = 1e3 / rc  # d2y/dx2 = 1 / R_c [1/mm] in um / mm^2
    ok = np.isfinite(curv) & (curv > 0)
    if not ok.any():
        return float("nan"), float("nan")
    est = true_um_per_mm2[ok] / curv[ok]
    med = float(np.median(est))
    return med, float(np.median(np.abs(est - med)) / med)


def knife_bottom_angles_from_counts(counts, counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> np.ndarray:
    """Spindle angles [rad] at which each knife is lowest, from encoder counts (Tables 8.6-8.7)."""
    return TWO_PI * (np.asarray(counts, np.float64) % counts_per_rev) / counts_per_rev


def attribute_marks(mark_x_mm, table_mm, spindle_angle_rad, knife_bottom_angles_rad,
                    tolerance_rad: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which knife cut each mark, from synchronised feed and spindle encoder samples.

    Returns per mark (knife, revolution, error_rad), the columns ``CutterMarks.with_knives`` fills:
    the 0-based knife (-1 unknown), the 0-based turn (knife 0 opens it) counted from knife 0's first
    lowest point in the log (-1 if unknown or cut before it) and the spindle angle at the mark minus
    the knife's lowest-point angle (NaN if unknown).

    A knife path bottoms out when the knife is at its lowest while that workpiece point is
    under the cutterhead axis; pass each mark's path vertex (``CutterMarks.vertex_mm``: a
    short mark on the flank of a long one has its lowest point at a cusp, not at the vertex).
    In the project's workpiece frame a point's x is the table position at that instant, so
    the spindle angle at the mark is the logged angle interpolated at table position = mark
    x; the knife whose lowest-point angle is nearest
    (within ``tolerance_rad``, default half the smallest angular gap between knives) cut it.
    Mark order is never used: hidden knives and run-out reorder or drop marks.
    """
    xm = np.asarray(mark_x_mm, np.float64).ravel()
    tab = np.asarray(table_mm, np.float64).ravel()
    ang = np.unwrap(np.asarray(spindle_angle_rad, np.float64).ravel())
    bottoms = np.asarray(knife_bottom_angles_rad, np.float64).ravel()
    if tab.size != ang.size or tab.size < 2:
        raise ValueError(f"encoder log: got {tab.size} table and {ang.size} angle samples; "
                         "expected the same number, at least 2")
    if np.any(np.diff(tab) <= 0):
        raise ValueError("table_mm: expected strictly increasing positions (feed forward only)")
    if bottoms.size == 0:
        raise ValueError("knife_bottom_angles_rad: expected at least one knife")
    if tolerance_rad is None:
        if bottoms.size > 1:
            srt = np.sort(np.mod(bottoms, 2 * math.pi))
            gaps = np.diff(np.concatenate((srt, [srt[0] + 2 * math.pi])))
            tolerance_rad = 0.5 * float(gaps.min())
        else:
            tolerance_rad = math.pi
    theta = np.interp(xm, tab, ang)
    inside = (xm >= tab[0]) & (xm <= tab[-1])
    err = np.angle(np.exp(1j * (theta[:, None] - bottoms[None, :])))
    best = np.argmin(np.abs(err), axis=1)
    best_err = err[np.arange(xm.size), best]
    ok = inside & (np.abs(best_err) <= tolerance_rad)
    # Revolution: a turn starts with knife 0 and holds the others in angular order behind it;
    # counted from knife 0's first lowest point in the log.
    behind = np.mod(bottoms - bottoms[0], TWO_PI)
    first0 = bottoms[0] + TWO_PI * math.ceil((ang[0] - bottoms[0]) / TWO_PI - 1e-12)
    start = theta - best_err - behind[best]  # knife 0's lowest point opening that turn
    rev = np.round((start - first0) / TWO_PI).astype(int)
    ok_rev = ok & (rev >= 0)
    return np.where(ok, best, -1), np.where(ok_rev, rev, -1), np.where(ok, best_err, np.nan)


def marks_as_dicts(marks: CutterMarks, units: str = "um") -> list[dict]:
    """Position, width and height of each mark, rounded, for JSON (``height`` if not in um)."""
    key = "height_um" if units == "um" else "height"
    return [{"x_mm": round(float(x), 4), "width_mm": round(float(w), 4), key: round(float(h), 4)}
            for x, w, h in zip(marks.x_mm, marks.width_mm, marks.height_um)]
