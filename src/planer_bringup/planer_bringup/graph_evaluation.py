"""What the graph scenarios compute from topics: eq. 8.2 over ground-truth and measured cuttermarks of one
stretch, the diagnosis of a stretch, the vibration at the front bearing over whole revolutions.

Plain functions over the observer's recorded messages (``graph_runner``): no waiting, no graph.
"""
from __future__ import annotations

import math

import numpy as np

from vision_ps.correction_cycle import same_mark
from planer_tools.machine_facts import TWO_PI

from .cutting import (SAMPLE_REVS)
from .graph_runner import GraphError
from .quality import mean_width_per_knife, surface_quality




def _measured_marks(measured, lo: float, hi: float, tol_mm: float):
    """Attributed camera marks inside [lo, hi] from every measured quality, each mark once:
    (knife, left, right, width, x, bottom; bottom NaN unless the mark is a trough of its own)."""
    out = []
    for q in measured:
        bottoms = q.mark_bottom_um if len(q.mark_bottom_um) == len(q.mark_knife) else [math.nan] * len(q.mark_knife)
        for k, a, b, w, x, z in zip(q.mark_knife, q.mark_left_mm, q.mark_right_mm, q.mark_width_mm, q.mark_x_mm,
                                    bottoms):
            if k < 0 or a < lo - tol_mm or b > hi + tol_mm:
                continue
            if any(same_mark(a, b, m[1], m[2]) for m in out):
                continue
            out.append((int(k), float(a), float(b), float(w), float(x), float(z)))
    return sorted(out, key=lambda m: m[1])


def _covered(measured, block, pitch_mm) -> bool:
    """The camera has measured every mark of the ground-truth block (a stitch seam may lose one)."""
    lo, hi = min(block.mark_left_mm), max(block.mark_right_mm)
    marks = _measured_marks(measured, lo, hi, 0.5 * pitch_mm)
    return all(any(same_mark(a, b, m[1], m[2]) for m in marks)
               for a, b in zip(block.mark_left_mm, block.mark_right_mm))


def truth_summary(block, knives: int) -> dict:
    """The plant's exact figures of one ground-truth block (SurfaceQuality, eq. 8.2)."""
    lo, hi = float(min(block.mark_left_mm)), float(max(block.mark_right_mm))
    return {"width_sd_mm": float(block.width_sd_mm), "rmax_um": float(block.rmax_um),
            "visible_knives": [int(k) + 1 for k in block.visible_knives], "marks": len(block.mark_width_mm),
            "expected_marks": knives * SAMPLE_REVS,
            "mean_width_mm_per_knife": mean_width_per_knife(block.mark_knife, block.mark_width_mm),
            "window_mm": [round(lo, 3), round(hi, 3)]}


def _evaluate(block, observer, knives: int, pitch_mm: float) -> dict:
    """Eq. 8.2 over one ground-truth block (the plant's figures) and over the camera's marks of the same stretch
    (``quality.surface_quality``: a knife is visible where one of its marks is a trough of its own)."""
    lo, hi = float(min(block.mark_left_mm)), float(max(block.mark_right_mm))
    expected = knives * SAMPLE_REVS
    truth = truth_summary(block, knives)
    marks = _measured_marks(observer.measured, lo, hi, 0.5 * pitch_mm)
    truth["_profile"] = _profile_xy(observer.gt_profiles, lo, hi)
    xm, heights = _profile_xy(observer.measured_profiles, lo, hi)   # the camera's, over the same stretch
    q = surface_quality([m[3] for m in marks], [m[0] for m in marks], expected, pitch_mm, heights,
                        own=[math.isfinite(m[5]) for m in marks])
    truth["measured"] = {"_profile": (xm, heights), **{k: v for k, v in q.items() if k != "expected_marks"}}
    return truth


def _profile_xy(profiles, lo, hi):
    """Heights over [lo, hi] (above their lowest) from the profile holding most of them."""
    best_x, best_h = np.zeros(0), np.zeros(0)
    for p in profiles:
        x = p.start_position_mm + p.sample_spacing_mm * np.arange(len(p.heights))
        sel = (x >= lo) & (x <= hi)
        if sel.sum() > best_x.size:
            best_x, best_h = x[sel], np.asarray(p.heights)[sel]
    return best_x, (best_h - best_h.min()) if best_h.size else best_h


def _blocks_after(qualities, x_mm: float) -> list:
    return [q for q in qualities if len(q.mark_left_mm) and min(q.mark_left_mm) >= x_mm]


def _front_bearing(rows, reference_msg, rpm: float):
    """(angle rad, vertical position um, reference um) at the front bearing from SpindleSample rows
    (probes, eq. 6.1; the reference the controller tracks there, 0 without one)."""
    from planer_tools.frames import sensor_to_actuator_um
    from spindle_control.reference import ReferenceProfile
    from spindle_control.ros_conversions import reference_from_msg
    ang = np.array([s[2] for s in rows])
    _, y = sensor_to_actuator_um(np.array([s[3] for s in rows]), np.array([s[4] for s in rows]))
    ref = ReferenceProfile(reference_from_msg(reference_msg), rpm).evaluate_um(ang) if reference_msg else 0 * ang
    return ang, np.asarray(y), np.asarray(ref)


def _one_revolution(obs, reference_msg, rpm: float) -> dict:
    """Front-bearing vertical position against the reference over the last full turn."""
    from spindle_control.reference import CUTTERHEAD_RATIO
    rows = [s for s in obs.last_samples if s[5]]
    if not rows:
        return {}
    last_rev = rows[-1][1] - 1
    ang, y, ref = _front_bearing([s for s in rows if s[1] == last_rev], reference_msg, rpm)
    return {"angle_deg": np.degrees(ang).round(3).tolist(), "position_um": y.round(4).tolist(),
            "reference_um": ref.round(4).tolist(), "cutterhead_ratio": CUTTERHEAD_RATIO}


def _controller(obs) -> dict:
    st = obs.status
    return {} if st is None else {
        "reference_revision": int(st.reference_revision), "saturation_count": int(st.saturation_count),
        "rms_tracking_error_um": float(st.rms_tracking_error_um), "vibration_amplitude_um":
        float(st.vibration_amplitude_um), "rejected_references": int(st.rejected_references),
        "watchdog_trips": int(st.watchdog_trips)}


def _plain(v):
    """A message field as JSON-able Python (numbers, strings, lists, nested messages as dicts)."""
    if isinstance(v, (bool, str)):
        return v
    if isinstance(v, float):
        return float(v)
    if hasattr(v, "get_fields_and_field_types"):
        return {k: _plain(getattr(v, k)) for k in v.get_fields_and_field_types()}
    if hasattr(v, "item") and getattr(v, "ndim", 1) == 0:
        return v.item()
    if isinstance(v, int):
        return int(v)
    try:
        return [_plain(x) for x in v]
    except TypeError:
        return str(v)


def diagnosis_fields(msg) -> dict:
    """Every field of a DefectDiagnosis but its header, read from the message itself (so a message with more
    fields gives them too); ``vibration_class`` as ``class``."""
    return {("class" if k == "vibration_class" else k): _plain(getattr(msg, k))
            for k in msg.get_fields_and_field_types() if k != "header"}


def _stamp_key(msg) -> tuple:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def _extent_mm(p) -> tuple:
    x0 = float(p.start_position_mm)
    return x0, x0 + float(p.sample_spacing_mm) * (len(p.heights) - 1)


def _coverage_mm(p, lo: float, hi: float) -> float:
    x0, x1 = _extent_mm(p)
    return max(0.0, min(x1, hi) - max(x0, lo))


def stretch_diagnosis(profiles, diagnoses, lo: float, hi: float) -> dict | None:
    """The diagnosis of the diagnosed profile covering most of [lo, hi] (matched by header stamp), with that
    profile's extent and the part of [lo, hi] it covers; None if no profile over the stretch is diagnosed."""
    by_stamp = {_stamp_key(d): d for d in diagnoses}
    best = max((p for p in profiles if _stamp_key(p) in by_stamp and _coverage_mm(p, lo, hi) > 0),
               key=lambda p: _coverage_mm(p, lo, hi), default=None)
    if best is None:
        return None
    x0, x1 = _extent_mm(best)
    return {**diagnosis_fields(by_stamp[_stamp_key(best)]), "profile_window_mm": [round(x0, 3), round(x1, 3)],
            "stretch_covered": _coverage_mm(best, lo, hi) / (hi - lo) if hi > lo else math.nan}


def _diagnoses(obs, lo: float, hi: float) -> list:
    """defect_classifier's diagnoses of the camera profiles overlapping [lo, hi] (matched by header stamp)."""
    stamps = {_stamp_key(p) for p in obs.measured_profiles if _extent_mm(p)[1] >= lo and _extent_mm(p)[0] <= hi}
    return [diagnosis_fields(d) for d in obs.diagnoses if _stamp_key(d) in stamps]


def stretch_samples(feed_log, lo_mm: float, hi_mm: float) -> tuple:
    """(first, last) plant sample index while the table moved from ``lo_mm`` to ``hi_mm`` (workpiece x = table
    position when the point is under the cutterhead), interpolated between FeedSamples."""
    log = np.asarray(list(feed_log), dtype=float).reshape(-1, 2)
    idx, pos = log[:, 0], log[:, 1]
    moving = np.r_[np.diff(pos) > 0, True]              # at rest: the last sample before it moves on
    idx, pos = idx[moving], pos[moving]
    if pos.size < 2 or lo_mm < pos[0] or hi_mm > pos[-1]:
        raise GraphError(f"table log: {lo_mm:.1f}-{hi_mm:.1f} mm outside the logged "
                         f"{pos[0] if pos.size else math.nan:.1f}-{pos[-1] if pos.size else math.nan:.1f} mm")
    return int(math.floor(np.interp(lo_mm, pos, idx))), int(math.ceil(np.interp(hi_mm, pos, idx)))


def once_per_rev_um(angle_rad, y_um) -> tuple:
    """(once-per-revolution amplitude of ``y_um`` [um], revolutions used) over the whole revolutions from the
    start of an unwrapped angle; NaN without a whole revolution."""
    th, y = np.asarray(angle_rad, dtype=float), np.asarray(y_um, dtype=float)
    revs = int(math.floor((th[-1] - th[0]) / TWO_PI)) if th.size >= 2 else 0
    if revs < 1:
        return math.nan, 0
    sel = th < th[0] + revs * TWO_PI
    return float(abs(2.0 * np.mean(y[sel] * np.exp(-1j * th[sel])))), revs


def true_vibration(rec: dict, first: int, last: int, reference_msg, rpm: float) -> dict:
    """The cutterhead's once-per-revolution vibration [um] over plant samples ``first``..``last`` from the plant's
    ground truth (``plant_sim.truth_log.load_truth``): its height minus the run-out reference it tracks there (the
    pulses are wanted motion; none before identification)."""
    from spindle_control.reference import CUTTERHEAD_RATIO, ReferenceProfile
    from spindle_control.ros_conversions import reference_from_msg
    sel = (rec["sample_index"] >= first) & (rec["sample_index"] <= last)
    th = rec["revolution"][sel] * TWO_PI + rec["angle_rad"][sel]
    y = rec["cutterhead_um"][sel]
    if reference_msg is not None:
        y = y - ReferenceProfile(reference_from_msg(reference_msg), rpm).evaluate_um(np.mod(th, TWO_PI)) \
            * CUTTERHEAD_RATIO
    amp, revs = once_per_rev_um(th, y)
    return {"true_vibration_um": amp, "true_vibration_revolutions": revs, "true_vibration_samples": [first, last]}


def _tracked_reference(obs):
    """The RunoutReference message the controller tracks now (its status' revision), None before tracking."""
    st = obs.status
    if st is None or st.mode != st.MODE_TRACKING:
        return None
    return next((r for r in reversed(obs.references) if r.revision == st.reference_revision), None)
