"""The scenarios' evaluators: what a run's ground-truth record measures (plain functions, no ROS).

A record is the plant's cutterhead trajectory at its integration rate (``time_s``, ``angle_rad``,
``revolution``, ``cutterhead_um``, ``voltage_v``), from the in-process scenarios or a real-time run's truth
log; every back-end evaluates with these.

Measurement (honest, from ground truth): the cutterhead vertical displacement of the plant
(1.26 x front bearing, Table 6.1; ``SpindleReading.cutterhead_vertical_um``) against the
reference at the cutterhead, after >= 1.5 s and >= 50 revolutions of settling, over 20 revolutions.
* Eq. 8.2: e_avg = mean over the non-zero pulses of |(y_ref - y_actual) / y_ref| x 100 at each
  pulse's midpoint C (the knife's lowest point, interpolated in the 10 kHz record).  ``y_actual``
  is taken relative to the reference knife's level at that instant (interpolated between its
  lowest points just before and after), because that is what eq. 7.1 compensates (every knife tip
  at the reference knife's level; a common offset of all knives only moves the whole surface).
  The absolute version (relative to 0 um) is reported too, ``average_error_absolute_pct``: it also
  contains the eddy-current probe drift (+-2 um per minute, section 8.4; the probes drift, the
  controller follows them), which no probe-based controller can see.  Each pulse's error is the
  mean over the measured revolutions of |error| at its C (``error_of_mean_pct``: error of the
  mean level).  Efficiency = 100 - e_avg (Tables 8.2, 8.5).
* Vibration amplitude: half the peak-to-peak of the revolution-synchronous average of the ground
  truth (the periodic, once-per-revolution-and-harmonics part: what imbalance causes);
  ``..._raw_amplitude_um`` is half the peak-to-peak of the raw signal including noise-driven motion,
  ``..._first_harmonic_um`` the once-per-revolution amplitude alone.
"""
from __future__ import annotations

import math

import numpy as np

from planer_tools.machine_facts import CUTTERHEAD_RATIO, ENCODER_COUNTS_PER_REV, TWO_PI
from spindle_control.disturbance import estimate_vibration
from spindle_control.reference import RunoutReference

__all__ = ["pulse_errors", "vibration_amplitudes"]


def _synchronous_average(angle, y, bins: int = 200):
    idx = np.minimum((angle / TWO_PI * bins).astype(int), bins - 1)
    s = np.bincount(idx, weights=y, minlength=bins)
    c = np.bincount(idx, minlength=bins)
    ok = c > 0
    avg = s[ok] / c[ok]
    return avg


def vibration_amplitudes(rec) -> dict:
    y, ang = rec["cutterhead_um"], rec["angle_rad"]
    avg = _synchronous_average(ang, y)
    x1, _, _ = estimate_vibration(ang, y)
    return {"amplitude_um": float(0.5 * (avg.max() - avg.min())), "first_harmonic_um": x1,
            "raw_amplitude_um": float(0.5 * (y.max() - y.min()))}


def pulse_errors(rec, reference: RunoutReference, counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> dict:
    """Eq. 8.2 at each pulse midpoint C (see module docstring), from the ground-truth record.

    ``y_actual`` of knife i = cutterhead position when knife i is lowest minus the reference knife's
    level at that instant, interpolated linearly in time between the reference knife's lowest
    points just before and just after (eq. 7.1 compares radii at the same time; the probe drift
    makes the level wander by ~0.03 um between two passes 45 ms apart at 1000 rpm).
    """
    ang, y, revs = rec["angle_rad"], rec["cutterhead_um"], rec["revolution"]
    unwrapped = revs * TWO_PI + ang
    knife_rad = [TWO_PI * c / counts_per_rev for c in reference.knife_position_counts]
    e = list(reference.runout_um)
    ref_k = reference.reference_knife

    def value_at(target):
        j = np.searchsorted(unwrapped, target)
        if not 0 < j < unwrapped.size:
            return math.nan
        f = (target - unwrapped[j - 1]) / (unwrapped[j] - unwrapped[j - 1])
        return float(y[j - 1] + f * (y[j] - y[j - 1]))

    rev_ids = np.unique(revs)[1:-1]          # whole revolutions only
    at_c = np.full((rev_ids.size, len(e)), np.nan)
    level = np.full((rev_ids.size, len(e)), np.nan)
    th_ref = knife_rad[ref_k]
    for ri, rv in enumerate(rev_ids):
        for i, th in enumerate(knife_rad):
            t = rv * TWO_PI + th
            at_c[ri, i] = value_at(t)
            before = rv * TWO_PI + th_ref - (TWO_PI if th_ref > th else 0.0)
            after = before + TWO_PI
            if i == ref_k:
                level[ri, i] = at_c[ri, i]
            else:
                f = (t - before) / TWO_PI
                level[ri, i] = (1 - f) * value_at(before) + f * value_at(after)
    ok = np.all(np.isfinite(at_c), axis=1) & np.all(np.isfinite(level), axis=1)
    at_c, level = at_c[ok], level[ok]
    rel = at_c - level
    pulses = []
    for i, ei in enumerate(e):
        if i == ref_k or ei == 0:
            continue
        err_rel = np.abs((ei - rel[:, i]) / ei) * 100.0
        err_abs = np.abs((ei - at_c[:, i]) / ei) * 100.0
        pulses.append({"knife": i + 1, "reference_um": ei, "count": int(reference.knife_position_counts[i]),
                       "measured_um": float(np.mean(rel[:, i])), "measured_absolute_um": float(np.mean(at_c[:, i])),
                       "error_pct": float(np.mean(err_rel)), "error_absolute_pct": float(np.mean(err_abs)),
                       "error_worst_pct": float(np.max(err_rel)),
                       "error_of_mean_pct": float(abs(ei - np.mean(rel[:, i])) / abs(ei) * 100.0)})
    avg = float(np.mean([p["error_pct"] for p in pulses])) if pulses else 0.0
    avg_abs = float(np.mean([p["error_absolute_pct"] for p in pulses])) if pulses else 0.0
    return {"average_error_pct": avg, "efficiency_pct": 100.0 - avg, "average_error_absolute_pct": avg_abs,
            "pulses": pulses, "revolutions_measured": int(at_c.shape[0]),
            "reference_knife_level_um": float(np.mean(at_c[:, ref_k])) if at_c.size else math.nan}


def _phasor(rec):
    y = rec["cutterhead_um"] / CUTTERHEAD_RATIO
    th = rec["angle_rad"]
    return complex(2 * np.mean(y * np.cos(th)), 2 * np.mean(y * np.sin(th)))


def _plateau_errors(rec, ref: RunoutReference, rpm: float) -> dict:
    """Steady-state error: the mean tracking error over whole revolutions (what integral action
    removes), in % of the mean reference; plus each pulse top's level (mean over its last 40 %)."""
    from spindle_control.reference import ReferenceProfile
    ang, y = rec["angle_rad"], rec["cutterhead_um"]
    prof = ReferenceProfile(ref, rpm)
    r = prof.evaluate_um(ang) * CUTTERHEAD_RATIO
    revs = rec["revolution"]
    whole = (revs > revs[0]) & (revs < revs[-1])
    mean_err = float(np.mean(r[whole] - y[whole]))
    width = ref.pulse_width_fraction * TWO_PI / len(ref.runout_um)
    res = []
    for i, (e, c) in enumerate(zip(ref.runout_um, ref.knife_position_counts)):
        d = np.mod(ang - TWO_PI * c / ENCODER_COUNTS_PER_REV + math.pi, TWO_PI) - math.pi
        sel = (d > 0.1 * width) & (d < 0.5 * width)
        if e == 0 or not np.any(sel):
            continue
        level = float(np.mean(y[sel]))
        res.append({"knife": i + 1, "reference_um": e, "pulse_top_um": level,
                    "pulse_top_error_pct": 100.0 * (e - level) / e})
    return {"steady_state_error_um": mean_err, "steady_state_error_pct": 100.0 * mean_err / float(np.mean(r[whole])),
            "pulses": res, "overshoot_pct": float(100.0 * (np.max(y) - max(ref.runout_um)) / max(ref.runout_um))}
