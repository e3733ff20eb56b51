"""What the machine knows about its knives and spindle, brought to one profile's marks.

Model (beyond the thesis; section 5.1: "the difference between the minima of the cuttermarks will
reveal the knife run outs"):

* Static run-out.  A knife proud by r_k (RunoutReference.runout_um, radial at the tip) cuts r_k
  deeper, so every mark of knife k has its lowest point r_k below the others (``marks.py``).
* Compensation.  A controller tracking a reference q_k moves the cutterhead by it at each knife's
  pass (section 7.1), so the knife's effective run-out is r_k minus what the controller delivers.  It
  delivers q_k except what its reach clips off (ControllerStatus.reference_clipped_um, c_k), so the
  effective run-out is r_k - q_k + c_k (+ = still proud); with no controller tracking it, r_k.  The
  best known r_k is a measurement given apart from the reference (the dial gauge's readings: a reference
  may deliberately carry something else, e.g. zeros) or else the reference itself, when the effective
  run-out is c_k.  A common offset moves the whole surface (eq. 7.4) and is not seen.
* Detection limit.  A measurement of run-out within +-E per knife (the dial gauge: setting error plus
  half a graduation, ``dial_gauge.py``; its reference knife reads 0 exactly) leaves an unknown offset
  e_k, |e_k| <= E, on each knife's marks after removal.  The fitted sinusoid (a, b) of rate m is linear in
  the marks' lowest points, (a, b) = L e with L = (rows cos, sin of pinv(design)) summed over each
  knife's marks, so the largest amplitude the errors can fake is the support function of the box
  mapped by L: E max_phi sum_k |cos(phi) L_ak + sin(phi) L_bk| (``runout_error_amplitude_um``; 2.8 um for
  four evenly spaced knives at E = 2.5 um).  A worst case, not a quantile: the thesis states the
  gauge's error as a bound (section 8.4: within 1-3 um).  The camera's height noise adds 4 standard
  errors of the fit (``decision.detection_limit_um``).
* What is left.  With the radius, the profile is rebuilt from its marks without the run-outs: mark i
  is the parabola b_i + r_k(i) + (x - x_i)^2 / (2 R_e) about its lowest point (R_e as in ``marks.py``)
  and the surface their lower envelope (chapter 3), so the cusps move where the knives would put them;
  a knife whose marks are all cut away stays missing.  Without the radius each point is raised by the
  run-out of the knife whose mark (cusp to cusp) it lies in, which leaves steps at the cusps (they
  spoil the marks when the run-outs are comparable to the mark depth).  The diagnosis is made on that;
  an integer-per-revolution vibration is then no longer confounded with the known run-outs, provided
  three or more knives leave marks (their levels fix its amplitude and phase; two do not).
* Probes.  The eddy-current probes see the spindle directly: the once-per-revolution amplitude is
  a least-squares fit of c + a cos(theta) + b sin(theta) to each probe over whole revolutions of the
  encoder angle theta, the orbit radius sqrt((|A|^2 + |B|^2) / 2) (equal to either probe's amplitude
  for the circular orbit of an imbalance).  The probes sit at the front bearing and the surface shows
  the cutterhead, so only a gross disagreement (one sees a vibration the other does not, or a ratio
  beyond ``DISAGREEMENT_RATIO``) is a finding.

Which run-outs condition a profile (``runout_conditioning``): the measured ones when given for every knife,
else the reference a controller tracks, else the latest reference; compensated when a controller tracks one.
The knife that cut each mark comes from SurfaceQuality.mark_knife when the profile has one (the
vision pipeline knows it from the encoder); otherwise the cyclic order of the reference that best
explains the marks' levels is taken (a profile cannot say which knife is "knife 1") and noted.
"""
from __future__ import annotations

import math

import numpy as np

from .marks import CutterMarks, mark_phase

__all__ = ["DISAGREEMENT_RATIO", "PROBE_DETECTION_UM", "best_cyclic_knives", "compare_amplitudes",
           "effective_runouts_um", "knife_of_slot", "probe_contradicts", "probe_once_per_rev_um", "raise_marks_um",
           "rebuild_marks_um", "runout_conditioning", "runout_error_amplitude_um"]

DISAGREEMENT_RATIO = 2.0  # bearing and cutterhead amplitudes differ by the overhang: only a factor 2 is news
PROBE_DETECTION_UM = 0.5  # the probes' once-per-rev amplitude called a vibration (as the surface's threshold)
MIN_PROBE_REVS = 2.0
_SUPPORT_ANGLES = 1440   # phi grid of the support function: relative error below 1 - cos(pi / 2880) < 1e-6


def effective_runouts_um(runout_um, compensated: bool, clipped_um=None, measured_um=None) -> np.ndarray:
    """Per-knife effective run-out (+ = the knife's marks deeper), the model of the module docstring.

    Parameters
    ----------
    runout_um : sequence of float
        The reference q_k (RunoutReference.runout_um), per knife [um], + = proud.
    compensated : bool
        A controller is tracking this reference.
    clipped_um : sequence of float, optional
        ControllerStatus.reference_clipped_um [um]: the part of each run-out the reach left uncorrected.
    measured_um : sequence of float, optional
        The knives' measured run-outs r_k [um] when known apart from the reference (None: r_k = q_k).

    Returns
    -------
    numpy.ndarray
        r_k uncompensated; r_k - q_k + c_k compensated (c_k = 0 without a clipped list).
    """
    q = np.asarray(runout_um, float)
    r = q if measured_um is None else np.asarray(measured_um, float)
    if r.shape != q.shape:
        raise ValueError(f"measured run-outs: {r.size} values for {q.size} knives of the reference; expected one "
                         "per knife")
    if not compensated:
        return r.copy()
    clipped = np.zeros_like(q) if clipped_um is None or len(clipped_um) != q.size else np.asarray(clipped_um, float)
    return r - q + np.where(np.isfinite(clipped), clipped, 0.0)


def runout_conditioning(knives: int, tracked, latest, clipped_um=None, measured_um=None, measured_source: str = "",
                        measured_reference_knife: int = 0, runout_error_um: float = 0.0) -> tuple[dict, dict]:
    """(``diagnosis.diagnose`` keyword arguments, DefectDiagnosis fields saying what they were) for the run-outs
    of a profile cut by ``knives``; both say nothing when neither run-out list has one per knife.

    ``tracked``: the RunoutReference a controller tracks (None: no compensation), ``latest``: the latest one,
    ``clipped_um``: the tracking controller's reference_clipped_um, ``measured_um``: the knives' measured
    run-outs relative to ``measured_reference_knife`` (None: the reference's are the best known)."""
    fields = {"runout_reference_revision": -1, "compensation_active": False, "runout_source": "",
              "runout_error_um": 0.0}
    compensated = tracked is not None
    ref = tracked or latest
    measured = measured_um if measured_um and len(measured_um) == knives else None
    if measured is None and not (ref is not None and len(ref.runout_um) == knives):
        return {}, fields
    clipped = list(clipped_um) if compensated and clipped_um is not None else None
    if measured is not None:
        eff = effective_runouts_um(tracked.runout_um if compensated else measured, compensated, clipped,
                                   measured_um=measured)
        source = f"measured run-outs ({measured_source or 'measured_runouts_um'})"
        ref_knife = measured_reference_knife
    else:
        eff = effective_runouts_um(ref.runout_um, compensated, clipped)
        source = f"RunoutReference revision {ref.revision}"
        ref_knife = int(ref.reference_knife)
    if compensated:
        how = (f"compensated by revision {tracked.revision}: effective = measured - reference + what the reach "
               "clipped off" if measured is not None else "compensated: effective = what the reach clipped off")
    else:
        how = "uncompensated"
    kwargs = dict(knife_runouts_um=eff, conditioned_on=f"{source}, {how}", runout_error_um=runout_error_um,
                  runout_reference_knife=ref_knife)
    fields.update(runout_reference_revision=int(tracked.revision) if compensated else
                  (-1 if measured is not None else int(ref.revision)),
                  compensation_active=compensated, runout_source=source, runout_error_um=float(runout_error_um))
    return kwargs, fields


def knife_of_slot(marks: CutterMarks, mark_x_mm, mark_knife) -> np.ndarray | None:
    """Knife (0-based) of each mark slot, from the nearest measured mark's knife (SurfaceQuality).

    Parameters
    ----------
    marks : CutterMarks
        The diagnosis' marks (slot 0 = the first complete mark).
    mark_x_mm, mark_knife : sequence
        SurfaceQuality.mark_x_mm and .mark_knife (-1 = unknown).

    Returns
    -------
    numpy.ndarray or None
        Per slot, the majority knife; None unless the slots map one-to-one onto knives.
    """
    qx = np.asarray(mark_x_mm, float)
    qk = np.asarray(mark_knife, int)
    if qx.size == 0 or qx.size != qk.size or len(marks) == 0:
        return None
    n = marks.knife_count
    votes = np.zeros((n, n), int)
    for x, s in zip(marks.x_mm, marks.slot):
        i = int(np.argmin(np.abs(qx - x)))
        if abs(qx[i] - x) <= 0.5 * marks.pitch_mm and 0 <= qk[i] < n:
            votes[s, qk[i]] += 1
    seen = votes.sum(axis=1) > 0
    if not seen.any():
        return None
    knife = np.argmax(votes, axis=1)
    # knives follow each other along the workpiece: extend the slots seen to the unseen ones
    shifts = {int((knife[s] - s) % n) for s in np.flatnonzero(seen)}
    if len(shifts) != 1:
        return None
    return (np.arange(n) + shifts.pop()) % n


def best_cyclic_knives(marks: CutterMarks, effective_um) -> tuple[np.ndarray, float]:
    """Knife of each slot, the cyclic order for which the known run-outs best flatten the marks' levels.

    Returns
    -------
    (numpy.ndarray, float)
        Knife per slot and the rms [um] of the slots' mean lowest points raised by their knives' run-outs.
    """
    n = marks.knife_count
    eff = np.asarray(effective_um, float)
    level = np.array([marks.bottom_um[marks.slot == s].mean() if (marks.slot == s).any() else np.nan
                      for s in range(n)])
    ok = np.isfinite(level)
    best = (np.arange(n), math.inf)
    for shift in range(n):
        knife = (np.arange(n) + shift) % n
        left = level[ok] + eff[knife[ok]]
        rms = float(np.std(left)) if left.size else math.inf
        if rms < best[1] - 1e-12:
            best = (knife, rms)
    return best


def raise_marks_um(x_mm, height_um, marks: CutterMarks, offsets_um) -> np.ndarray:
    """The profile with each mark region (cusp to cusp) raised by its slot's offset [um].

    Points before the first and after the last complete mark take the slot of the pass that would
    cut them (pitch steps from the first mark).
    """
    x = np.asarray(x_mm, float)
    z = np.asarray(height_um, float)
    off = np.nan_to_num(np.asarray(offsets_um, float))
    if len(marks) == 0:
        return z.copy()
    n, p = marks.knife_count, marks.pitch_mm
    slot = np.rint((x - marks.x_mm[0]) / p).astype(int) % n
    idx = np.searchsorted(x, marks.x_mm).clip(0, x.size - 1)
    w = max(int(0.75 * p / (x[1] - x[0])), 1)
    lo = max(int(idx[0]) - w, 0)
    bounds = [lo + int(np.argmax(z[lo:idx[0] + 1]))]
    bounds += [int(a + np.argmax(z[a:b + 1])) for a, b in zip(idx[:-1], idx[1:])]
    bounds.append(int(idx[-1] + np.argmax(z[idx[-1]:idx[-1] + w + 1])))
    for i, s in enumerate(marks.slot):
        slot[bounds[i]:bounds[i + 1] + 1] = s
    return z + off[slot]


def rebuild_marks_um(x_mm, marks: CutterMarks, offsets_um, radius_mm: float, feed_mm_s: float,
                     rpm: float) -> np.ndarray:
    """The lower envelope of the marks' parabolas, each raised by its slot's offset (module docstring).

    Parameters
    ----------
    x_mm : numpy.ndarray
        Where to evaluate [mm].
    marks : CutterMarks
        The profile's complete marks.
    offsets_um : sequence of float
        Per slot [um], + = the slot's knife cuts deeper (raised by it).
    radius_mm, feed_mm_s, rpm : float
        Cutting conditions (R_e = R (1 + v_f / (R omega))^2).

    Returns
    -------
    numpy.ndarray
        Heights [um] on ``x_mm``.
    """
    x = np.asarray(x_mm, float)
    off = np.nan_to_num(np.asarray(offsets_um, float))
    omega = 2 * math.pi * rpm / 60.0
    r_eff_mm = radius_mm * (1 + feed_mm_s / (radius_mm * omega)) ** 2
    bottom = marks.bottom_um + off[marks.slot]
    out = np.empty_like(x)
    for lo in range(0, x.size, 4096):   # (points x marks) in chunks
        xs = x[lo:lo + 4096]
        arcs = bottom[None, :] + (xs[:, None] - marks.x_mm[None, :]) ** 2 / (2 * r_eff_mm) * 1e3
        out[lo:lo + 4096] = arcs.min(axis=1)
    return out


def probe_once_per_rev_um(angle_rad, a_um, b_um) -> float:
    """Once-per-revolution orbit radius [um] from the two probes (module docstring); NaN if too short.

    Parameters
    ----------
    angle_rad : sequence of float
        Encoder angle from the index [rad], unwrapped or not (NaN = index not yet seen: dropped).
    a_um, b_um : sequence of float
        SpindleSample.eddy_a_um / eddy_b_um at those angles.

    Returns
    -------
    float
        sqrt((|A|^2 + |B|^2) / 2), NaN with fewer than ``MIN_PROBE_REVS`` revolutions of samples.
    """
    th = np.asarray(angle_rad, float)
    a = np.asarray(a_um, float)
    b = np.asarray(b_um, float)
    ok = np.isfinite(th) & np.isfinite(a) & np.isfinite(b)
    th, a, b = th[ok], a[ok], b[ok]
    if th.size < 16:
        return math.nan
    revs = np.abs(np.diff(np.unwrap(th))).sum() / (2 * math.pi)
    if revs < MIN_PROBE_REVS:
        return math.nan
    design = np.column_stack((np.cos(th), np.sin(th), np.ones_like(th)))
    amp = []
    for y in (a, b):
        coef, *_ = np.linalg.lstsq(design, y, rcond=None)
        amp.append(math.hypot(coef[0], coef[1]))
    return float(math.sqrt(0.5 * (amp[0] ** 2 + amp[1] ** 2)))


def runout_error_amplitude_um(marks: CutterMarks, knife_of_slot, per_rev: float, feed_mm_s: float, rpm: float,
                              error_um: float, reference_knife: int | None = None) -> float:
    """Largest amplitude [um] of rate ``per_rev`` the run-outs' errors (|e_k| <= ``error_um``) can leave on the
    marks' sinusoid fit (``marks.fit_vibration``, constant + cos + sin): the module docstring's support function.

    Parameters
    ----------
    marks : CutterMarks
        The conditioned profile's marks.
    knife_of_slot : sequence of int
        The knife of each mark slot.
    per_rev : float
        The fitted rate [1/rev].
    error_um : float
        Bound of each knife's run-out error [um] (0 or NaN: exact, returns 0).
    reference_knife : int, optional
        The knife the measurement is relative to (its error is 0 by definition); None: every knife errs.
    """
    if not (math.isfinite(error_um) and error_um > 0) or len(marks) < 4:
        return 0.0
    folded = abs(per_rev - marks.knife_count * round(per_rev / marks.knife_count))
    if folded < 1e-9:
        return 0.0      # invisible rate: fitted amplitude 0 (marks.fit_vibration)
    phase = mark_phase(marks, per_rev, feed_mm_s, rpm)
    design = np.column_stack((np.cos(phase), np.sin(phase), np.ones(len(marks))))
    rows = np.linalg.pinv(design, rcond=1e-9)[:2]                       # (a, b) per lowest point
    knife = np.asarray(knife_of_slot, int)[marks.slot]
    per_knife = np.zeros((2, marks.knife_count))
    np.add.at(per_knife.T, knife, rows.T)                               # L: (a, b) per unit offset of a knife
    if reference_knife is not None and 0 <= int(reference_knife) < marks.knife_count:
        per_knife[:, int(reference_knife)] = 0.0
    phi = np.linspace(0.0, math.pi, _SUPPORT_ANGLES, endpoint=False)
    support = np.abs(np.cos(phi)[:, None] * per_knife[0] + np.sin(phi)[:, None] * per_knife[1]).sum(axis=1)
    return float(error_um * support.max())


def compare_amplitudes(surface_um: float, probe_um: float, threshold_um: float = PROBE_DETECTION_UM,
                       limit_um: float = 0.0) -> str | None:
    """A note when the surface's and the probes' once-per-rev amplitudes disagree grossly, else None.

    ``limit_um``: the surface's detection limit; a surface amplitude below it that the probes do not
    share is said to be within what the run-outs' errors can leave.
    """
    if not (math.isfinite(surface_um) and math.isfinite(probe_um)):
        return None
    big_s, big_p = surface_um >= threshold_um, probe_um >= threshold_um
    if not (big_s or big_p):
        return None
    ratio = surface_um / probe_um if probe_um > 0 else math.inf
    if big_s and big_p and 1 / DISAGREEMENT_RATIO <= ratio <= DISAGREEMENT_RATIO:
        return None
    if ratio > 1 and surface_um < limit_um:
        return (f"surface shows {surface_um:.2f} um once per revolution, the probes {probe_um:.2f} um: below the "
                f"detection limit ({limit_um:.2f} um), the pattern is knife run-out the measurement did not give "
                "(its error, a worn or moved knife), not a vibration of the spindle")
    if ratio > 1:
        return (f"surface shows {surface_um:.2f} um once per revolution, the probes {probe_um:.2f} um: "
                "a knife offset the reference does not know (a worn or moved knife), or a vibration of the "
                "cutterhead the probes at the bearing do not see")
    return (f"probes see {probe_um:.2f} um once per revolution, the surface {surface_um:.2f} um: a vibration "
            "the marks do not record (aliased by the knife count, cut away), or a run-out reference that "
            "cancels it wrongly")


def probe_contradicts(vibration_class: str, amplitude_um: float, probe_um: float, limit_um: float = 0.0) -> bool:
    """The probes contradict a once-per-revolution or "none" diagnosis (``compare_amplitudes`` on the diagnosed
    once-per-rev amplitude, 0 for "none", with the threshold raised to the surface's detection limit: the
    probes' vibration must be one the surface could show).  Other classes: the probes see once per rev only."""
    if vibration_class not in ("once_per_rev", "none") or not math.isfinite(probe_um):
        return False
    amp = float(amplitude_um) if vibration_class == "once_per_rev" else 0.0
    return compare_amplitudes(amp, probe_um, max(PROBE_DETECTION_UM, limit_um)) is not None
