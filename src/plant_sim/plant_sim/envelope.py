"""Lower envelope of knife-tip paths: which passes leave a mark and where their cusps are (section 3.5).

The machined surface is the lowest of all knife-tip paths.  The thesis finds each cusp by
intersecting the sampled paths of adjacent knives as straight segments (eq. 3.26) and therefore
needs very dense sampling for accurate cusps.  Here each cusp is solved exactly instead: the
two parametric paths are intersected by Newton's method in their two time parameters, started
from the crossing of the osculating parabolas at the two path bottoms; a few vectorised steps
reach machine precision for all pairs at once.  (The eq. 3.26 chord intersection survives in
``dense_reference``, the sampled baseline and test oracle.)

Hidden knives (no all-knife assumption): adjacent-pass cusps are computed, and a pass whose
left cusp does not lie left of its right cusp is nowhere the lowest of itself and its two
neighbours, so it leaves no mark; it is dropped and its neighbours are intersected directly.
This repeats until every remaining pass owns an interval.  The argument needs each pair of paths
to cross once near the bottom (true for arcs of similar radius; vibration would have to bend a
path by more than a pitch-induced slope, d*d_rev >~ p, to break it).

Written by hand: no maintained library extracts trochoid envelopes with exact cusps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .knife_paths import KnifePasses

_NEWTON_STEPS = 8
_TOLERANCE_MM = 1e-11


@dataclass(frozen=True)
class Envelope:
    """Visible passes in order along x and the cusps between consecutive ones.

    ``cusp_*[m]`` is the cusp between ``visible[m]`` and ``visible[m + 1]``; ``s_on_left`` and
    ``s_on_right`` are its parameters on those two passes.  A cusp x of -inf/+inf means the two
    paths do not cross near the bottom (one lies below the other throughout).
    """

    visible: np.ndarray
    cusp_x_mm: np.ndarray
    cusp_y_mm: np.ndarray
    s_on_left: np.ndarray
    s_on_right: np.ndarray


def _bottoms(passes: KnifePasses):
    """Bottom point and radius of curvature of every pass (for starting guesses)."""
    idx = np.arange(len(passes))
    x, y, dx, _, d2y = passes.position_and_slope(idx, np.zeros(len(passes)))
    return x, y, dx * dx / d2y


def crossings(passes: KnifePasses, left: np.ndarray, right: np.ndarray, bottoms):
    """Exact crossing of passes ``left[m]`` and ``right[m]``: x, y [mm], s on each."""
    bx, by, rho = bottoms
    xl, xr = bx[left], bx[right]
    gap = xr - xl
    rho_mean = 0.5 * (rho[left] + rho[right])
    # Crossing of two parabolas of equal curvature through the two bottoms.
    x_guess = 0.5 * (xl + xr) + rho_mean * (by[right] - by[left]) / gap
    w = passes.omega
    rl, rr = passes.radius[left], passes.radius[right]
    n = left.size
    s = np.concatenate((np.arcsin(np.clip((x_guess - xl) / rl, -1, 1)) / w,
                        np.arcsin(np.clip((x_guess - xr) / rr, -1, 1)) / w))
    idx = np.concatenate((left, right))
    s_max = passes.s_max
    for _ in range(_NEWTON_STEPS):
        x, y, dx, dy, _ = passes.position_and_slope(idx, s)
        f1 = x[:n] - x[n:]
        f2 = y[:n] - y[n:]
        dxl, dxr, dyl, dyr = dx[:n], dx[n:], dy[:n], dy[n:]
        det = dxr * dyl - dxl * dyr
        det = np.where(det == 0, 1e-300, det)
        # Newton step for F(sl, sr) = path_l(sl) - path_r(sr) = 0 (2x2 inverse, written out).
        ds_l = (-dyr * f1 + dxr * f2) / det
        ds_r = (-dyl * f1 + dxl * f2) / det
        s = np.clip(s - np.concatenate((ds_l, ds_r)), -s_max, s_max)
        if max(np.abs(f1).max(initial=0), np.abs(f2).max(initial=0)) < _TOLERANCE_MM:
            break
    x, y = passes.position(idx, s)
    ok = (np.abs(x[:n] - x[n:]) < 1e-7) & (np.abs(y[:n] - y[n:]) < 1e-7)
    cx = 0.5 * (x[:n] + x[n:])
    cy = 0.5 * (y[:n] + y[n:])
    if not ok.all():
        # No crossing near the bottom: one path is below the other wherever both exist.
        # Compare the parabola heights half-way between the bottoms.
        mid = 0.5 * (xl + xr)
        yl = by[left] + (mid - xl) ** 2 / (2 * rho[left])
        yr = by[right] + (mid - xr) ** 2 / (2 * rho[right])
        cx = np.where(ok, cx, np.where(yl < yr, np.inf, -np.inf))
        cy = np.where(ok, cy, np.nan)
    return cx, cy, s[:n], s[n:]


def lower_envelope(passes: KnifePasses) -> Envelope:
    """Passes that form the surface and their cusps (section 3.5, hidden knives removed)."""
    count = len(passes)
    bottoms = _bottoms(passes)
    visible = np.arange(count)
    # Cusp data stored per left pass; `partner[k]` is the right pass it was computed with.
    partner = np.full(count, -1)
    cx = np.empty(count)
    cy = np.empty(count)
    sl = np.empty(count)
    sr = np.empty(count)
    while True:
        left, right = visible[:-1], visible[1:]
        todo = partner[left] != right
        if todo.any():
            l_new, r_new = left[todo], right[todo]
            cx[l_new], cy[l_new], sl[l_new], sr[l_new] = crossings(passes, l_new, r_new, bottoms)
            partner[l_new] = r_new
        x = cx[left]
        hidden = np.zeros(visible.size, bool)
        # A pass whose left cusp is not left of its right cusp is never the lowest (see docstring).
        hidden[1:-1] = x[:-1] >= x[1:]
        if not hidden.any():
            break
        visible = visible[~hidden]
    left = visible[:-1]
    return Envelope(visible, cx[left], cy[left], sl[left], sr[left])

