"""Secondary quality loop (thesis section 7.6): dynamic run-out from the measured surface.

The reference the spindle tracks comes from the *static* run-outs (DTI, section 8.2; repeatable
to 1-3 um, section 8.4).  What the knives really leave - the *dynamic* run-out, i.e. what the
compensation still leaves - shows only in the surface.  This module estimates it from the
cuttermarks of one measured profile, with the knife that cut each mark known from the encoders
(``marks.attribute_marks``), and turns it into a corrected reference.  Pure numpy, no ROS.

Each measured cusp between passes a and b gives one run-out difference (parabolic knife paths near their
lowest points, ECAT eq. 3.25: c_ab = (x_a + x_b) / 2 + R_c (d_a - d_b) / (x_b - x_a)); each mark bottom gives
-d_k up to a level and tilt; a knife hidden between two passes is bounded from the cusp alone. Derivation:
``docs/vision/secondary-loop.md``.

Update (integral action on the measured residual):  r_k <- r_k + g d_k  per knife, each step
limited to +-``step_limit_um``, the reference knife stays 0 (eq. 7.1), the revision increments.
A confidence gate refuses the update (reference unchanged) when a visible knife has too few
marks, the cusp fit leaves residuals beyond what the camera's accuracy explains, or the cusp and
height estimates disagree.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from planer_tools.cuttermark_table import CutterMarks
from planer_tools.machine_facts import TWO_PI

__all__ = ["LoopConfig", "PassSchedule", "CutterMarks", "RunoutEstimate", "ReferenceUpdate",
           "pass_schedule", "marks_from_measurement", "marks_from_surface", "match_passes",
           "estimate_dynamic_runout", "update_reference"]



@dataclass(frozen=True)
class LoopConfig:
    """Gains, limits and the gate of the secondary loop.

    ``gain`` g of r <- r + g d (0.8: a 20 % margin on the loop gain for errors in R_c, the 1.26
    cutterhead ratio and the controller's tracking, still < 1 % left after three updates).
    ``step_limit_um``: largest change of one knife's reference per update (5 um: above the
    1-3 um repeatability of the static measurement, section 8.4, so one update can undo it).
    ``cusp_sd_mm`` / ``height_sd_um``: 1-sigma accuracy of one measured cusp position and one mark
    bottom height (what the simulated camera achieves: about 0.003 mm and 0.15-0.3 um); they weight
    the two estimates and set the gate.  ``converged_um``: every estimated |d| below it -> done.
    """

    gain: float = 1.0
    step_limit_um: float = 5.0
    min_marks_per_knife: int = 2
    cusp_sd_mm: float = 0.005
    height_sd_um: float = 0.3
    max_cusp_rms_mm: float = 0.02
    consistency_um: float = 1.0
    converged_um: float = 0.1
    use_heights: bool = True
    cusp_join_tolerance_mm: float = 0.05

    def __post_init__(self):
        def bad(name, expected):
            raise ValueError(f"LoopConfig.{name} = {getattr(self, name)!r}: expected {expected}")
        if not (math.isfinite(self.gain) and 0 < self.gain <= 1.5):
            bad("gain", "0 < gain <= 1.5")
        for name in ("step_limit_um", "cusp_sd_mm", "height_sd_um", "max_cusp_rms_mm", "consistency_um",
                     "converged_um", "cusp_join_tolerance_mm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "a finite value > 0")
        if not (isinstance(self.min_marks_per_knife, int) and self.min_marks_per_knife >= 1):
            bad("min_marks_per_knife", "an integer >= 1")


@dataclass(frozen=True)
class PassSchedule:
    """Every knife pass over a stretch of workpiece, from the feed and spindle encoders."""

    x_mm: np.ndarray        # workpiece x of the pass's lowest point, increasing
    knife: np.ndarray       # 0-based knife
    revolution: np.ndarray  # 0-based turn, counted from the first pass of knife 0 in the log

    def __len__(self) -> int:
        return int(self.x_mm.size)

    def select(self, lo_mm: float, hi_mm: float) -> "PassSchedule":
        keep = (self.x_mm >= lo_mm) & (self.x_mm < hi_mm)
        return PassSchedule(self.x_mm[keep], self.knife[keep], self.revolution[keep])

    def knife_pitch_mm(self) -> float:
        """Mean spacing of successive passes (the pitch of eq. 3.1)."""
        return float(np.mean(np.diff(self.x_mm))) if self.x_mm.size > 1 else float("nan")


def pass_schedule(table_mm, spindle_angle_rad, knife_bottom_angles_rad) -> PassSchedule:
    """Passes from a log of synchronised (table position, unwrapped spindle angle) samples.

    A knife is lowest when the spindle angle equals its lowest-point angle (Tables 8.6-8.7), and
    the point then under the cutterhead axis has workpiece x = the table position.  At constant
    feed and speed x is linear in the angle; a least-squares line through the log averages out
    both encoders' quantisation (0.01 mm, 0.18 deg).
    """
    tab = np.asarray(table_mm, np.float64).ravel()
    ang = np.asarray(spindle_angle_rad, np.float64).ravel()
    ok = np.isfinite(tab) & np.isfinite(ang)
    tab, ang = tab[ok], ang[ok]
    if tab.size < 2:
        raise ValueError(f"encoder log: {tab.size} valid samples; expected at least 2")
    ang = np.unwrap(ang)
    if np.any(np.diff(ang) <= 0):
        raise ValueError("spindle angle: expected a strictly increasing (unwrapped) angle")
    slope, icpt = np.polyfit(ang, tab, 1)
    bottoms = np.mod(np.asarray(knife_bottom_angles_rad, np.float64).ravel(), TWO_PI)
    behind = np.mod(bottoms - bottoms[0], TWO_PI)
    first0 = bottoms[0] + TWO_PI * math.ceil((ang[0] - bottoms[0]) / TWO_PI - 1e-12)
    n_rev = int(math.floor((ang[-1] - first0) / TWO_PI)) + 1
    th, kn, rv = [], [], []
    for r in range(-1, n_rev + 1):
        for k, b in enumerate(behind):
            t = first0 + TWO_PI * r + b
            if ang[0] <= t <= ang[-1]:
                th.append(t)
                kn.append(k)
                rv.append(r)
    th = np.asarray(th)
    order = np.argsort(th)
    return PassSchedule(icpt + slope * th[order], np.asarray(kn, int)[order], np.asarray(rv, int)[order])


def marks_from_measurement(measured: CutterMarks, knife, image_to_workpiece, revolution=None) -> CutterMarks:
    """Camera marks (image x) -> the workpiece frame, with each mark's 0-based knife filled in.

    ``knife`` (and ``revolution``) per mark as ``marks.attribute_marks`` gives them;
    ``image_to_workpiece`` maps image x [mm] to workpiece x (e.g. ``registration.image_to_workpiece_mm``
    with the encoder's table position); it may reverse the direction (image x runs along -x), so
    the cusps are swapped and the marks re-ordered.  The mark's lowest point is the knife's own only
    when the fitted arc's vertex lies inside the mark: elsewhere ``bottom_um`` is NaN.
    """
    def to_w(v):
        return np.asarray(image_to_workpiece(np.asarray(v, np.float64)), np.float64)
    a, b = to_w(measured.left_mm), to_w(measured.right_mm)
    own = np.isclose(np.asarray(measured.x_mm), np.asarray(measured.vertex_mm), rtol=0, atol=1e-9)
    swap = a > b
    moved = measured.with_columns(
        x_mm=to_w(measured.x_mm), vertex_mm=to_w(measured.vertex_mm),
        left_mm=np.minimum(a, b), right_mm=np.maximum(a, b), width_mm=np.maximum(a, b) - np.minimum(a, b),
        left_um=np.where(swap, measured.right_um, measured.left_um),
        right_um=np.where(swap, measured.left_um, measured.right_um),
        bottom_um=np.where(own, measured.bottom_um, np.nan))
    moved = moved.with_knives(knife, revolution)
    return moved[np.argsort(moved.left_mm)]


def marks_from_surface(surface, x_offset_mm: float = 0.0) -> CutterMarks:
    """Ground-truth marks of a ``plant_sim.ecat.Surface`` moved by ``x_offset_mm`` into the workpiece
    frame (``CutProfile.start_position_mm - surface.x_mm[0]``); ``bottom_um`` NaN where the lowest
    point is a cusp (as ``marks_from_measurement``)."""
    t = surface.marks
    own = ~(np.isclose(t.x_mm, t.left_mm, rtol=0, atol=1e-9) | np.isclose(t.x_mm, t.right_mm, rtol=0, atol=1e-9))
    return t.with_columns(x_mm=t.x_mm + x_offset_mm, left_mm=t.left_mm + x_offset_mm,
                          right_mm=t.right_mm + x_offset_mm, bottom_um=np.where(own, t.bottom_um, np.nan))


def match_passes(marks: CutterMarks, passes: PassSchedule) -> np.ndarray:
    """Index into ``passes`` of the pass that cut each mark (-1: none).

    The pass of the mark's knife nearest to the mark's centre (passes of one knife are a whole
    revolution apart, the centre moves by at most about half a pitch with run-out); if two
    marks claim one pass the nearer keeps it.
    """
    out = np.full(len(marks), -1, int)
    dist = np.full(len(marks), np.inf)
    centre = marks.centre_mm
    for i in range(len(marks)):
        k = marks.knife[i]
        if k < 0:
            continue
        cand = np.flatnonzero(passes.knife == k)
        if cand.size == 0:
            continue
        j = cand[np.argmin(np.abs(passes.x_mm[cand] - centre[i]))]
        spacing = passes.knife_pitch_mm() * max(1, int(np.max(passes.knife)) + 1)
        if abs(passes.x_mm[j] - centre[i]) < 0.5 * spacing:
            out[i], dist[i] = j, abs(passes.x_mm[j] - centre[i])
    for j in np.unique(out[out >= 0]):
        claim = np.flatnonzero(out == j)
        if claim.size > 1:
            keep = claim[np.argmin(dist[claim])]
            out[claim[claim != keep]] = -1
    return out


@dataclass(frozen=True)
class RunoutEstimate:
    """Dynamic run-out of every knife relative to the reference knife [um at the cutterhead]."""

    runout_um: tuple            # NaN for a hidden knife
    bound_um: tuple             # hidden knife: its run-out is at most this; NaN otherwise
    hidden_knives: tuple        # 0-based knives with no mark in the measured stretch
    marks_per_knife: tuple
    from_cusps_um: tuple
    from_heights_um: tuple      # NaN where not estimated
    cusp_rms_mm: float          # fit residual of the cusp equation
    height_rms_um: float
    registration_mm: float      # common cusp offset delta
    cusps_used: int
    heights_used: int
    curvature_radius_mm: float
    reference_knife: int
    confident: bool
    reasons: tuple = field(default=())

    def to_dict(self) -> dict:
        f = lambda v: [None if not math.isfinite(x) else round(float(x), 4) for x in v]  # noqa: E731
        return {"runout_um": f(self.runout_um), "bound_um": f(self.bound_um),
                "hidden_knives": [k + 1 for k in self.hidden_knives],
                "marks_per_knife": list(self.marks_per_knife), "from_cusps_um": f(self.from_cusps_um),
                "from_heights_um": f(self.from_heights_um), "cusp_rms_mm": self.cusp_rms_mm,
                "height_rms_um": self.height_rms_um, "registration_mm": self.registration_mm,
                "cusps_used": self.cusps_used, "heights_used": self.heights_used,
                "confident": self.confident, "reasons": list(self.reasons)}


def _lstsq(rows, rhs, sd):
    a = np.asarray(rows, np.float64)
    b = np.asarray(rhs, np.float64)
    w = 1.0 / np.asarray(sd, np.float64)
    sol, *_ = np.linalg.lstsq(a * w[:, None], b * w, rcond=None)
    return sol, b - a @ sol


def estimate_dynamic_runout(marks: CutterMarks, passes: PassSchedule, knife_count: int,
                            reference_knife: int, curvature_radius_mm: float,
                            config: LoopConfig | None = None) -> RunoutEstimate:
    """Run-out of each knife from one profile's marks (module docstring: cusp and bound equations).

    ``passes``: the passes of the measured stretch (``pass_schedule(...).select(lo, hi)``);
    ``curvature_radius_mm``: R_c of the knife path at its lowest point
    (``marks.curvature_radius_mm(R, feed, rpm)``).  Marks outside the passes are ignored.
    """
    cfg = config or LoopConfig()
    n = int(knife_count)
    if not 0 <= reference_knife < n:
        raise ValueError(f"reference_knife = {reference_knife}: expected 0..{n - 1}")
    rc = float(curvature_radius_mm)
    if not (math.isfinite(rc) and rc > 0):
        raise ValueError(f"curvature_radius_mm = {curvature_radius_mm!r}: expected a finite radius > 0")
    pidx = match_passes(marks, passes)
    use = np.flatnonzero(pidx >= 0)
    use = use[np.argsort(passes.x_mm[pidx[use]])]
    kn = marks.knife[use]
    xp = passes.x_mm[pidx[use]]
    counts = tuple(int(np.sum(kn == k)) for k in range(n))
    visible = [k for k in range(n) if counts[k] > 0]
    hidden = tuple(k for k in range(n) if counts[k] == 0)
    reasons = []
    nan = (math.nan,) * n

    def refuse(why):
        return RunoutEstimate(nan, nan, hidden, counts, nan, nan, math.nan, math.nan, math.nan, 0, 0, rc,
                              reference_knife, False, tuple(reasons + [why]))

    if len(visible) < 2:
        return refuse(f"only {len(visible)} knife left marks; need two to compare")
    # cusp equations between successive measured marks; hidden passes between them
    anchor = reference_knife if counts[reference_knife] else visible[0]
    cols = [k for k in visible if k != anchor]
    col = {k: i for i, k in enumerate(cols)}
    nd = len(cols)
    c_rows, c_rhs, between = [], [], []
    for i in range(use.size - 1):
        a, b = use[i], use[i + 1]
        gap = marks.left_mm[b] - marks.right_mm[a]
        if abs(gap) > cfg.cusp_join_tolerance_mm:
            continue                                    # not one cusp (a mark missing in the data)
        c = 0.5 * (marks.right_mm[a] + marks.left_mm[b])
        xa, xb = xp[i], xp[i + 1]
        s = xb - xa
        row = np.zeros(nd + 1)
        g = rc / s * 1e-3                               # mm of cusp shift per um of run-out difference
        if kn[i] in col:
            row[col[kn[i]]] += g
        if kn[i + 1] in col:
            row[col[kn[i + 1]]] -= g
        row[nd] = 1.0                                   # registration offset delta
        c_rows.append(row)
        c_rhs.append(c - 0.5 * (xa + xb))
        j0, j1 = pidx[a], pidx[b]
        for j in range(min(j0, j1) + 1, max(j0, j1)):
            between.append((int(passes.knife[j]), float(passes.x_mm[j]), c, int(kn[i]), float(xa)))
    if len(c_rows) < nd + 2:
        return refuse(f"{len(c_rows)} cusps for {nd} run-outs and the registration; need {nd + 2}")
    sol_c, res_c = _lstsq(c_rows, c_rhs, np.full(len(c_rows), cfg.cusp_sd_mm))
    rank = np.linalg.matrix_rank(np.asarray(c_rows))
    if rank < nd + 1:
        return refuse("the cusps do not connect every visible knife")
    d_c = np.full(n, math.nan)
    d_c[anchor] = 0.0
    for k, i in col.items():
        d_c[k] = sol_c[i]
    delta = float(sol_c[nd])
    cusp_rms = float(np.sqrt(np.mean(res_c ** 2)))
    # heights: bottom = level + tilt (x - xm) - d
    d_h = np.full(n, math.nan)
    h_rms, n_h = math.nan, 0
    hb = marks.bottom_um[use]
    okh = np.isfinite(hb)
    combined = d_c.copy()
    if cfg.use_heights and okh.sum() >= nd + 3:
        xm = float(np.mean(xp[okh]))
        h_rows, h_rhs = [], []
        for i in np.flatnonzero(okh):
            row = np.zeros(nd + 2)
            if kn[i] in col:
                row[col[kn[i]]] = -1.0
            row[nd] = 1.0
            row[nd + 1] = xp[i] - xm
            h_rows.append(row)
            h_rhs.append(hb[i])
        if np.linalg.matrix_rank(np.asarray(h_rows)) == nd + 2:
            sol_h, res_h = _lstsq(h_rows, h_rhs, np.full(len(h_rows), cfg.height_sd_um))
            n_h = len(h_rows)
            h_rms = float(np.sqrt(np.mean(res_h ** 2)))
            d_h[anchor] = 0.0
            for k, i in col.items():
                d_h[k] = sol_h[i]
            # combined weighted least squares: cusp rows (delta) and height rows (level, tilt)
            rows = [np.r_[r[:nd], r[nd], 0.0, 0.0] for r in c_rows] + [np.r_[r[:nd], 0.0, r[nd], r[nd + 1]]
                                                                       for r in h_rows]
            sds = [cfg.cusp_sd_mm] * len(c_rows) + [cfg.height_sd_um] * len(h_rows)
            sol, _ = _lstsq(rows, list(c_rhs) + list(h_rhs), sds)
            for k, i in col.items():
                combined[k] = sol[i]
            delta = float(sol[nd])
    # the gate
    for k in visible:
        if counts[k] < cfg.min_marks_per_knife:
            reasons.append(f"knife {k + 1}: {counts[k]} mark(s), need {cfg.min_marks_per_knife}")
    if cusp_rms > cfg.max_cusp_rms_mm:
        reasons.append(f"cusp fit residual {cusp_rms:.4f} mm > {cfg.max_cusp_rms_mm:g} mm: the marks do not "
                       "follow the knife geometry")
    if n_h:
        worst = max(abs(d_c[k] - d_h[k]) for k in visible)
        if worst > cfg.consistency_um:
            reasons.append(f"cusp and height estimates differ by {worst:.2f} um > {cfg.consistency_um:g} um")
    # hidden knives: upper bound d_k <= d_a - ((c - x_a)^2 - (c - x_k)^2) / (2 R_c), c corrected by delta
    bound = np.full(n, math.nan)
    for k, xk, c, ka, xa in between:
        if counts[k]:
            continue
        cc = c - delta
        b = combined[ka] - ((cc - xa) ** 2 - (cc - xk) ** 2) / (2.0 * rc) * 1e3
        bound[k] = b if not math.isfinite(bound[k]) else min(bound[k], b)
    for k in hidden:
        if k != reference_knife and not math.isfinite(bound[k]):
            reasons.append(f"knife {k + 1} left no mark and no cusp bounds it")
    if anchor != reference_knife:
        # the reference knife is hidden: in the anchor's frame d_ref <= B, so every visible knife is proud
        # of it by at least d_v - B; that least run-out is the estimate (an update then lifts them)
        shift = -bound[reference_knife]
        if not math.isfinite(shift):
            reasons.append("the reference knife left no mark and no cusp bounds it")
            shift = 0.0
        for arr in (combined, d_c, d_h):
            for k in visible:
                arr[k] += shift
        for k in hidden:
            if k != reference_knife:
                bound[k] += shift
        bound[reference_knife] = math.nan
        combined[reference_knife] = d_c[reference_knife] = 0.0
    for k in hidden:
        if k != reference_knife:
            combined[k] = math.nan
    return RunoutEstimate(tuple(float(v) for v in combined), tuple(float(v) for v in bound), hidden, counts,
                          tuple(float(v) for v in d_c), tuple(float(v) for v in d_h), cusp_rms, h_rms, delta,
                          len(c_rows), n_h, rc, reference_knife, not reasons, tuple(reasons))


@dataclass(frozen=True)
class ReferenceUpdate:
    """A corrected run-out reference (or the old one, with the reason, if the gate refused)."""

    runout_um: tuple
    revision: int
    applied: bool
    step_um: tuple
    converged: bool
    reason: str

    def to_dict(self) -> dict:
        return {"runout_um": [round(float(v), 4) for v in self.runout_um], "revision": self.revision,
                "applied": self.applied, "step_um": [round(float(v), 4) for v in self.step_um],
                "converged": self.converged, "reason": self.reason}


def update_reference(runout_um, reference_knife: int, revision: int, estimate: RunoutEstimate,
                     config: LoopConfig | None = None, max_abs_runout_um: float | None = None) -> ReferenceUpdate:
    """r_k <- r_k + clip(g d_k, +-step) (integral action); hidden knife: r_k - step (it must come down).

    The reference knife stays 0 (eq. 7.1); ``max_abs_runout_um`` (e.g. the actuators' reach at the
    cutterhead) clips the result; a new revision is issued only when something changed.
    """
    cfg = config or LoopConfig()
    r = np.asarray(runout_um, np.float64).copy()
    n = r.size
    if len(estimate.runout_um) != n:
        raise ValueError(f"estimate for {len(estimate.runout_um)} knives, reference for {n}")
    if estimate.reference_knife != reference_knife:
        raise ValueError(f"estimate relative to knife {estimate.reference_knife + 1}, reference to knife "
                         f"{reference_knife + 1}")
    zero = (0.0,) * n
    if not estimate.confident:
        return ReferenceUpdate(tuple(r), int(revision), False, zero, False,
                               "gate: " + "; ".join(estimate.reasons))
    d = np.asarray(estimate.runout_um, np.float64)
    step = np.zeros(n)
    lim = cfg.step_limit_um
    for k in range(n):
        if k == reference_knife:
            continue
        if k in estimate.hidden_knives:
            step[k] = -lim                       # recessed by at least the bound: bring it down
        else:
            step[k] = float(np.clip(cfg.gain * d[k], -lim, lim))
    new = r + step
    new[reference_knife] = 0.0
    if max_abs_runout_um is not None:
        new = np.clip(new, -max_abs_runout_um, max_abs_runout_um)
        new[reference_knife] = 0.0
    step = new - r
    visible = [k for k in range(n) if k not in estimate.hidden_knives]
    converged = (not estimate.hidden_knives) and all(abs(d[k]) <= cfg.converged_um for k in visible)
    changed = bool(np.any(np.abs(step) > 1e-12))
    reason = "converged" if converged else ("hidden knives pushed down: " + ", ".join(
        str(k + 1) for k in estimate.hidden_knives) if estimate.hidden_knives else "updated")
    return ReferenceUpdate(tuple(float(v) for v in new), int(revision) + (1 if changed else 0), changed,
                           tuple(float(v) for v in step), converged, reason)
