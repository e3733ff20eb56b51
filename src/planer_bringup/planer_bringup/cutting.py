"""Whole-machine cutting scenarios (sections 8.3-8.4) and the secondary quality loop (section 7.6).

In-process: the machine of ``cut_machine`` (lock-step, as ``scenarios``) cuts the workpiece and
records the ground-truth surface the knives leave (ECAT, chapter 3); the camera simulation
(``vision_ps.camera_sim``) photographs that surface moving at the feed speed and the camera
pipeline's core (``vision_ps.pair_pipeline``) reconstructs it (dynamic photometric stereo,
chapter 4).  Every result is given twice: from the ground-truth surface and from the camera.

Evaluation (section 8.4).  A sample length of three revolutions in the middle of the cut; its
passes (knife x revolution) come from the feed and spindle encoders (``secondary_loop.pass_schedule``).
Figures by ``quality.surface_quality`` (shared with the graph runner):
* Eq. 8.2: SD = sqrt(1/N_c sum (S_i - S)^2), S = the desired pitch v / (N n) (eq. 3.1), N_c =
  knives x 3; a knife that left no mark counts as S_i = 0, as Table 8.8 does.
* R_max: peak to valley of the profile over the sample length.
* Visible knives (1-based): knives with at least one mark in the sample length.  The camera
  attributes each measured mark to a knife from the encoders (``marks.attribute_marks``).
Camera (choices, Appendix E camera): 256-row area of interest, 12-bit, beech texture (the
thesis' four-knife tests were on steamed beech), triggered from the feed-table encoder
(0.01 mm/count), exposure so that the blur is at most 0.05 mm with the gain raised to match
(at most 24.4 dB), the pair's overlap centred on the sample length.

Uncompensated = the passive spindle (0 V: no controller); compensated = this controller
(``preset_controller_config``: LQG + harmonic learning, which also cancels imbalance) tracking
the run-out reference of Table 8.1's shape with the static run-outs as pulses (placed by the controller
within its two-sided reach, ``reference.place_within_reach``: a no-op for the Table 8.7 head).  The static
run-outs are what a user measures on the stopped spindle before cutting: a simulated dial gauge
(``dial_gauge.DialGauge()``: 1 um graduation, +-2 um setting error, section 8.4), named in the JSON
(``static_measurement``).  The same machine then cuts with the plant's exact run-outs, an oracle
(``compensated_exact_runouts_oracle``): the gap between the two is what the secondary loop can still
gain.  No effect of the wood is modelled (only kinematics and the machine's dynamics): the thesis'
1.26 mm (Table 8.8) and 3.46 mm (section 8.4) uncompensated SDs contain a knife that vanished on
beech, which the kinematics of its stated run-outs do not give.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from planer_tools import thesis_reference
from planer_tools.progress import phase

from spindle_control.reference import CUTTERHEAD_RATIO, RunoutReference, table_8_1_reference
from planer_tools.machine_facts import TWO_PI

from .cut_machine import (SETTLE_REVS, SETTLE_S, TABLE_8_6_CUTTERHEAD, TABLE_8_7_CUTTERHEAD,
                          CutRecord, Cutterhead, CuttingMachine, _say, imbalance_at_knife)
from .dial_gauge import DialGauge
from .cut_quality import (SAMPLE_REVS, _camera_setup, camera_measurement, camera_quality,
                          ground_truth_quality, sample_window)
from .scenarios import identify_on_machine

__all__ = ["Cutterhead", "TABLE_8_7_CUTTERHEAD", "TABLE_8_6_CUTTERHEAD", "CuttingMachine", "CutRecord",
           "CUTTING_SCENARIOS", "run_cutting", "run_cutting_imbalance", "run_two_knife", "run_secondary_loop",
           "two_knife_widths_mm", "static_measurement", "ORACLE", "CUT_KEYS", "SECONDARY_LOOP_GAUGE",
           "ground_truth_quality", "camera_measurement", "camera_quality", "sample_window", "imbalance_at_knife",
           "TABLE_8_8", "SECTION_8_4", "TWO_KNIFE_RUNS", "SETTLE_S", "SETTLE_REVS"]

CUTTING_SCENARIOS = ("cutting", "cutting-imbalance", "two-knife", "secondary-loop")
PITCH_MM = 2.0                    # section 8.4: 2 mm waviness pitch
MIN_MARK_FRACTION = 0.1           # two-knife finish: the narrowest mark at least a tenth of the pitch
ORACLE = "compensated_exact_runouts_oracle"       # the cut compensated with the plant's exact run-outs
EXACT_NOTE = "oracle: the plant's exact run-outs, which no static measurement gives"
CUT_KEYS = ("uncompensated", "compensated", ORACLE)
SECONDARY_LOOP_GAUGE = DialGauge(error_um=3.0)    # the top of section 8.4's 1-3 um: work for the loop


def _table_8_8() -> dict:
    """Table 8.8 as rpm -> {uncompensated,compensated}_{sd_mm,rmax_um} (for the JSON; never inputs)."""
    out: dict = {}
    for finish, rmax_um, *_, sd_mm in thesis_reference.table("table_8_8_quality")["rows"]:
        kind, rpm, _unit = finish.split()
        out.setdefault(int(rpm), {}).update({f"{kind}_sd_mm": sd_mm, f"{kind}_rmax_um": rmax_um})
    return out


_S84 = thesis_reference.table("section_8_4_imbalance_cut")
TABLE_8_8 = _table_8_8()
SECTION_8_4 = {"imbalance_g_mm": float(_S84["imbalance_g_mm"]), "rpm": float(_S84["rpm"]),
               "feed_mm_s": float(_S84["feed_mm_s"]), "vibration_um": float(_S84["vibration_um_at_cutterhead"]),
               "uncompensated_sd_mm": _S84["sd_uncompensated_mm"], "compensated_sd_mm": _S84["sd_compensated_mm"],
               "residual_vibration_um": float(_S84["residual_vibration_um"])}
_T86 = thesis_reference.table("table_8_6_two_knife")
TWO_KNIFE_RUNS = {int(r["rpm"]): float(r["feed_mm_s"]) for r in _T86["runs"]}   # Table 8.6: rpm -> feed mm/s


# ------------------------------------------------------------------------------- evaluation


def _revs_to_cut(record_rev_mm: float, speed_mm_s: float) -> int:
    """Enough revolutions for the camera pair (52 mm view plus the travel between the frames)."""
    cam, *_ = _camera_setup(speed_mm_s)
    from vision_ps.camera_sim import trigger_step_counts
    span = cam.width_px / cam.px_per_mm + trigger_step_counts(speed_mm_s, cam) * cam.mm_per_count + 16.0
    return max(SAMPLE_REVS + 4, int(math.ceil(span / record_rev_mm)))


def _finish(record: CutRecord, seed: int, label: str, progress: bool) -> dict:
    window = sample_window(record)
    truth = ground_truth_quality(record, window)
    with phase(f"{label}, camera measurement", enabled=progress):
        meas = camera_quality(record, window, seed)
    truth["measured"] = meas
    truth["true_dynamic_runout_um"] = list(record.true_dynamic_runout_um(*window))
    truth["_record"] = record
    truth["_window"] = window
    return truth


def _model(model, preset, seed, progress):
    return model if model is not None else identify_on_machine(preset, seed, progress=progress)


def static_measurement(head: Cutterhead, seed: int, gauge: DialGauge | None = None) -> dict:
    """The static run-outs a user measures on the stopped spindle before cutting (``dial_gauge``), as the JSON
    gives them: the instrument, its readings and the true run-outs (both relative to the reference knife)."""
    gauge = gauge if gauge is not None else DialGauge()
    return {**gauge.to_dict(), "seed": int(seed), "measured_runout_um": list(gauge.measure(head, seed)),
            "true_runout_um": list(gauge.relative_runouts(head.runout_um, head.reference_knife))}


def _compensated_cut(mach: CuttingMachine, ref: RunoutReference, revs: int, seed: int, label: str,
                     progress: bool) -> dict:
    """Switch ``ref`` in, settle, cut and evaluate; the controller's figures of the cut beside."""
    mach.compensate(ref)
    mach.settle(label)
    sat_settled = mach.controller.status().saturation_count
    comp = _finish(mach.cut(revs, label), seed, label, progress)
    st = mach.controller.status()
    comp["reference_um"] = [float(v) for v in ref.runout_um]
    comp["controller"] = {"saturation_count": st.saturation_count,
                          "saturation_count_cut": st.saturation_count - sat_settled,      # during the cut only
                          "vibration_amplitude_um": st.vibration_amplitude_um,
                          "rms_tracking_error_um": st.rms_tracking_error_um, "harmonics": st.harmonics,
                          "reach_um": mach.controller.reach_um(), "reference_offset_um": st.reference_offset_um,
                          "reference_clipped_um": list(st.reference_clipped_um),
                          "reference_residual_tir_um": st.reference_residual_tir_um}
    return comp


def _compare(name: str, rpm: float, feed: float, head: Cutterhead, seed: int, model, preset: str, imbalance,
             progress: bool, shape: RunoutReference | None = None) -> dict:
    """Cut passive, then compensated with the dial gauge's run-outs, then (the oracle) with the exact ones, on
    the same machine; evaluate each.  The reference is Table 8.1's pulse train (or ``shape``'s) carrying the
    run-outs."""
    label = f"{name} {rpm:g} rpm"
    mach = CuttingMachine(head, rpm, feed, seed, model, preset, imbalance, progress)
    rev_mm = feed * 60.0 / rpm
    revs = _revs_to_cut(rev_mm, feed)
    static = static_measurement(head, seed)
    mach.settle(f"{label} uncompensated")
    unc = _finish(mach.cut(revs, f"{label} uncompensated"), seed, f"{label} uncompensated", progress)
    base = shape if shape is not None else table_8_1_reference(rpm, head.knife_counts, (0.0,) * head.knives)
    ref = replace(base, runout_um=tuple(static["measured_runout_um"]), reference_knife=head.reference_knife)
    comp = _compensated_cut(mach, ref, revs, seed + 17, f"{label} compensated (dial gauge)", progress)
    exact = replace(ref, runout_um=tuple(float(v) for v in head.runout_um), revision=ref.revision + 1)
    oracle = _compensated_cut(mach, exact, revs, seed + 29, f"{label} compensated (exact run-outs, oracle)",
                              progress)
    oracle["note"] = f"{EXACT_NOTE}; the gap to 'compensated' is what the secondary loop can still gain"
    pitch = feed / (head.knives * rpm / 60.0)
    return {"rpm": rpm, "feed_mm_s": feed, "pitch_mm": pitch, "knives": head.knives, "cutterhead": head.name,
            "true_runout_um": list(head.runout_um), "knife_counts": list(head.knife_counts),
            "static_measurement": static, "reference_um": [float(v) for v in ref.runout_um],
            "sample_revolutions": SAMPLE_REVS, "uncompensated": unc, "compensated": comp, ORACLE: oracle,
            "preset": preset, "seed": seed}


def _feed_for_pitch(rpm: float, knives: int, pitch_mm: float = PITCH_MM) -> float:
    return pitch_mm * knives * rpm / 60.0                                    # eq. 3.1


def run_cutting(rpm: float = 1000.0, preset: str = "rig", seed: int = 0, model=None, progress: bool = False) -> dict:
    """Table 8.7 cutterhead, 2 mm pitch (133.3 mm/s at 1000 rpm, 533.3 mm/s at 4000 rpm), without and with
    run-out compensation (Table 8.8)."""
    head = TABLE_8_7_CUTTERHEAD
    model = _model(model, preset, seed, progress)
    out = _compare("cutting", rpm, _feed_for_pitch(rpm, head.knives), head, seed, model, preset, None, progress)
    out["thesis"] = {"table": "8.8", **TABLE_8_8.get(int(round(rpm)), {}),
                     "note": "measured on steamed beech (knife 2 vanished uncompensated); kinematics alone "
                             "give about 0.40 mm with all four knives visible"}
    return out


def run_cutting_imbalance(rpm: float = 1500.0, preset: str = "rig", seed: int = 0, model=None,
                          progress: bool = False) -> dict:
    """Section 8.4: 4060 g mm at knife 4's angle, 1500 rpm, 200 mm/s (2 mm pitch); compensation = run-out
    reference + this controller's imbalance cancellation (harmonic learning)."""
    head = TABLE_8_7_CUTTERHEAD
    model = _model(model, preset, seed, progress)
    masses = imbalance_at_knife(head, 3, SECTION_8_4["imbalance_g_mm"])
    feed = SECTION_8_4["feed_mm_s"] if abs(rpm - 1500.0) < 1e-9 else _feed_for_pitch(rpm, head.knives)
    out = _compare("cutting-imbalance", rpm, feed, head, seed, model, preset, masses, progress)
    out["imbalance_g_mm"] = SECTION_8_4["imbalance_g_mm"]
    out["imbalance_angle_rad"] = masses[0].angle_rad
    out["thesis"] = {"section": "8.4", **{k: SECTION_8_4[k] for k in ("uncompensated_sd_mm", "compensated_sd_mm",
                                                                        "vibration_um", "residual_vibration_um")},
                     "note": "the thesis saw a single-knife finish on wood; kinematics alone give about 0.66 mm "
                             "uncompensated with all knives visible"}
    for key in CUT_KEYS:
        out[key]["vibration_um"] = _vibration_um(out[key]["_record"])
    return out


def _vibration_um(record: CutRecord) -> float:
    """Once-per-revolution amplitude [um] of the cutterhead height minus the run-out reference it
    tracks (the reference's pulses are wanted motion, not vibration); ground truth, whole revolutions."""
    th = record.true_angle_rad
    whole = (th >= th[0] - th[0] % TWO_PI + TWO_PI) & (th < th[-1] - th[-1] % TWO_PI)
    th, y = th[whole], record.true_vertical_um[whole]
    if record.reference is not None:
        from spindle_control.reference import ReferenceProfile
        prof = ReferenceProfile(record.reference, record.rpm, reach_um=record.reference_reach_um)
        y = y - prof.evaluate_um(np.mod(th, TWO_PI)) * CUTTERHEAD_RATIO
    return float(abs(2.0 * np.mean(y * np.exp(-1j * th))))


def two_knife_widths_mm(pitch_mm: float, curvature_radius_mm: float, runout_um: float) -> tuple:
    """Mark widths (short knife, proud knife) of a two-knife cut whose proud knife cuts ``runout_um`` deeper:
    both marks are arcs of radius R_c at their lowest points (parabolas y = x^2 / 2 R_c, eq. 3.2 /
    ``curvature_radius_mm``), one pitch apart; the short knife's mark ends where the proud knife's
    neighbouring arcs cross it, x = (p^2 - 2 R_c d) / 2 p either side (0: the short knife vanishes)."""
    p, d = float(pitch_mm), abs(float(runout_um)) * 1e-3
    half = min(p, max(0.0, (p * p - 2.0 * curvature_radius_mm * d) / (2.0 * p)))
    return 2.0 * half, 2.0 * p - 2.0 * half


def run_two_knife(rpm: float = 2400.0, preset: str = "rig", seed: int = 0, model=None, progress: bool = False,
                  reference: RunoutReference | None = None) -> dict:
    """Table 8.6 (70 um TIR) at 1200 rpm / 200 mm/s or 2400 rpm / 240 mm/s.

    The reference carries the dial gauge's reading of the Table 8.6 run-outs (0, about 70 um; eq. 7.1; the
    oracle the exact 0, 70 um).  They span about 55.6 um at the
    front bearing, more than the actuators' one-sided reach (``SpindleController.reach_um()``, about
    16 um, 20.6 um at the cutterhead), so the controller places them about a common offset within its
    two-sided reach and clips the rest (``reference.place_within_reach``): the short knife is moved
    down and the proud knife up by the same reach, as in section 8.3 (+-18 um at the front ring).
    ``reference``: the pulse train's shape (default: Table 8.1's at this speed); its run-outs are replaced by
    the gauge's readings (the oracle: the exact ones).
    """
    if int(round(rpm)) not in TWO_KNIFE_RUNS:
        raise ValueError(f"two-knife runs at Table 8.6's {' or '.join(str(k) for k in TWO_KNIFE_RUNS)} rpm")
    head = TABLE_8_6_CUTTERHEAD
    feed = TWO_KNIFE_RUNS[int(round(rpm))]
    model = _model(model, preset, seed, progress)
    out = _compare("two-knife", rpm, feed, head, seed, model, preset, None, progress, reference)
    ctl = out["compensated"]["controller"]
    out["reach_at_cutterhead_um"] = ctl["reach_um"] * CUTTERHEAD_RATIO
    out["reference_offset_um"] = ctl["reference_offset_um"]            # cutterhead, + = up
    out["reference_clipped_um"] = ctl["reference_clipped_um"]
    out["residual_tir_um"] = ctl["reference_residual_tir_um"]          # what the placed reference leaves
    from vision_ps.marks import curvature_radius_mm
    pitch = out["pitch_mm"]
    rc = curvature_radius_mm(head.radius_mm, feed, rpm)
    thesis_fix = 2 * 18.0 * CUTTERHEAD_RATIO                             # +-18 um at the front ring
    thesis_w = two_knife_widths_mm(pitch, rc, 70.0 - 46.0)
    out["expected_widths_mm"] = {k: list(two_knife_widths_mm(pitch, rc, out[k]["true_dynamic_runout_um"][1]))
                                 for k in CUT_KEYS}   # from the ground-truth run-out
    out["thesis"] = {"table": "8.6", "front_ring_pulses_um": [-18.0, 18.0],
                     "compensated_tir_um": 46.0, "compensated_tir_from_pulses_um": thesis_fix,
                     "residual_tir_um": 70.0 - 46.0, "residual_widths_mm": list(thesis_w),
                     "uncompensated": "single-knife finish (6 mm marks) at 2400 rpm",
                     "compensated": "two-knife finish (3 mm marks)",
                     "note": "section 8.3: the +-18 um front-ring pulses 'compensate for a TIR of about 46 um' "
                             f"(36 um x 1.26 = {thesis_fix:.1f} um), so 24 um of the 70 um stay; at a {pitch:g} mm "
                             f"pitch that leaves marks of about {thesis_w[0]:.2f} / {thesis_w[1]:.2f} mm, a two-knife "
                             "finish with a 3 mm mean, not uniform 3 mm marks.  This controller's reach is "
                             f"+-{ctl['reach_um']:.2f} um at the front bearing (identified gain x 0.9 x 150 V), "
                             "less than the thesis' 18 um"}
    for key in CUT_KEYS:
        for src in (out[key], out[key]["measured"]):
            widths = src["mean_width_mm_per_knife"]
            src["min_width_mm"] = float(min(src["_widths_mm"])) if src["_widths_mm"] else math.nan
            src["mean_width_mm"] = float(np.mean(src["_widths_mm"])) if src["_widths_mm"] else math.nan
            # every pass of both knives leaves a mark of at least a tenth of the pitch (a narrower
            # sliver on a cusp is not a cuttermark the eye, or the camera at 0.04 mm/px, counts)
            src["two_knife_finish"] = bool(sorted(widths) == ["1", "2"] and src["marks"] == src["expected_marks"]
                                           and src["min_width_mm"] >= MIN_MARK_FRACTION * pitch)
        tdr = out[key]["true_dynamic_runout_um"]
        out[key]["true_residual_tir_um"] = float(max(tdr) - min(tdr))   # ground truth, knife heights at C
    return out


def _estimate(record: CutRecord, meas: dict, config):
    """Dynamic run-out from every complete mark the camera measured (the pair's whole overlap)."""
    from vision_ps.marks import curvature_radius_mm
    from vision_ps.secondary_loop import estimate_dynamic_runout
    marks = meas["marks"]
    lo = float(np.min(marks.left_mm)) if len(marks) else 0.0
    hi = float(np.max(marks.right_mm)) if len(marks) else 0.0
    passes = record.passes().select(lo, hi)
    rc = curvature_radius_mm(record.head.radius_mm, record.feed_mm_s, record.rpm)
    return estimate_dynamic_runout(meas["marks"], passes, record.head.knives, record.head.reference_knife, rc, config)


def run_secondary_loop(rpm: float = 1000.0, preset: str = "rig", seed: int = 0, model=None, progress: bool = False,
                       max_passes: int = 5, static_error_um: float = SECONDARY_LOOP_GAUGE.error_um,
                       config=None) -> dict:
    """Section 7.6's secondary loop on the ``cutting`` machine.

    The static run-outs are measured with a dial gauge (``dial_gauge.DialGauge``: 1 um graduation, a
    +-``static_error_um`` setting error, seeded; the reference knife is 0 by definition).  Each pass: settle on
    the current reference, cut, photograph, estimate the dynamic run-out, update the reference
    (``vision_ps.secondary_loop``).  Stops when the estimate says converged.  For comparison the same
    machine then cuts with the exact run-outs (``exact_reference``, an oracle).
    """
    from vision_ps.secondary_loop import LoopConfig, update_reference
    cfg = config or LoopConfig()
    head = TABLE_8_7_CUTTERHEAD
    model = _model(model, preset, seed, progress)
    feed = _feed_for_pitch(rpm, head.knives)
    mach = CuttingMachine(head, rpm, feed, seed, model, preset, None, progress)
    reach = mach.controller.reach_um() * CUTTERHEAD_RATIO
    gauge = replace(SECONDARY_LOOP_GAUGE, error_um=static_error_um)
    static = static_measurement(head, seed, gauge)
    measured = tuple(static["measured_runout_um"])
    ref = table_8_1_reference(rpm, head.knife_counts, (0.0,) * head.knives)
    ref = replace(ref, runout_um=measured, reference_knife=head.reference_knife, revision=1)
    revs = _revs_to_cut(feed * 60.0 / rpm, feed)
    passes, converged = [], False
    for k in range(1, max_passes + 1):
        label = f"secondary-loop pass {k}"
        mach.compensate(ref)
        mach.settle(label)
        rec = mach.cut(revs, label)
        window = sample_window(rec)
        truth = ground_truth_quality(rec, window)
        with phase(f"{label}, camera measurement", enabled=progress):
            cam = camera_quality(rec, window, seed + 31 * k)
        est = _estimate(rec, cam["_measurement"], cfg)
        upd = update_reference(ref.runout_um, ref.reference_knife, ref.revision, est, cfg, 0.98 * reach)
        residual = max(abs(e - r) for e, r in zip(head.runout_um, ref.runout_um))
        passes.append({"pass": k, "revision": ref.revision, "reference_um": list(ref.runout_um),
                       "residual_runout_um": residual, "width_sd_mm": truth["width_sd_mm"],
                       "measured_width_sd_mm": cam["width_sd_mm"], "visible_knives": truth["visible_knives"],
                       "measured_visible_knives": cam["visible_knives"],
                       "true_dynamic_runout_um": list(rec.true_dynamic_runout_um(*window)),
                       "estimate": est.to_dict(), "update": upd.to_dict()})
        _say(progress, f"{label}: residual {residual:.3f} um, width SD {truth['width_sd_mm']:.4f} mm, "
                       f"estimate {[round(v, 2) for v in est.runout_um]} um")
        if upd.converged:
            converged = True
            break
        if upd.applied:
            ref = replace(ref, runout_um=upd.runout_um, revision=upd.revision)
    # the same machine with the exact run-outs (the `cutting` result it should reach)
    exact = replace(ref, runout_um=tuple(head.runout_um), revision=ref.revision + 1)
    mach.compensate(exact)
    mach.settle("secondary-loop exact run-outs")
    rec = mach.cut(revs, "secondary-loop exact run-outs")
    window = sample_window(rec)
    ex = ground_truth_quality(rec, window)
    ex_cam = camera_quality(rec, window, seed + 999)
    final = passes[-1]
    return {"rpm": rpm, "feed_mm_s": feed, "pitch_mm": PITCH_MM, "static_error_um": static_error_um,
            "true_runout_um": list(head.runout_um), "measured_static_runout_um": list(measured),
            "static_measurement": static,
            "loop": {"gain": cfg.gain, "step_limit_um": cfg.step_limit_um, "converged_um": cfg.converged_um,
                     "min_marks_per_knife": cfg.min_marks_per_knife, "consistency_um": cfg.consistency_um},
            "passes": passes, "converged": converged, "passes_run": len(passes),
            "final_residual_runout_um": final["residual_runout_um"], "final_width_sd_mm": final["width_sd_mm"],
            "final_measured_width_sd_mm": final["measured_width_sd_mm"],
            "exact_reference": {"width_sd_mm": ex["width_sd_mm"], "measured_width_sd_mm": ex_cam["width_sd_mm"],
                                "note": EXACT_NOTE},
            "preset": preset, "seed": seed}
