"""The whole machine as a ROS graph (Figure 1.6): the cutting scenarios run by the nodes themselves.

``cutting`` and ``secondary-loop`` of ``planer-machine`` in ``--graph`` (every node in this process,
one executor) or ``--processes`` (one process per node, started as ``ros2 run`` would: the
executable ``lib/<package>/<node>`` of the install prefix with ``--ros-args -p ...``).  Nodes:

    spindle_plant (lock-step) -- runout_reference -- lqg_controller (identified through Identify)
    dps_camera -- dps_pipeline -- defect_classifier (measured profiles) [-- runout_corrector]

and an observer that only listens (``graph_runner``; it calls Identify, as an operator would).  Everything the
JSON reports is computed from topics: eq. 8.2 over the three revolutions of a ground-truth block
(``/surface/ground_truth_quality``, the plant's exact ECAT marks) and over the camera's marks of
the same stretch (``/surface/quality``).  ``uncompensated`` = the controller before identification
(no model: 0 V, a passive spindle, as the in-process ``cutting`` scenario); ``compensated`` = after
identification, the static reference switched in and the learning settled (1.5 s and 50
revolutions, ``cutting.SETTLE_S``/``SETTLE_REVS``).  The static reference is the dial gauge's reading
(``cutting.static_measurement``, the same seeded draw as in-process), given to ``runout_reference`` as an
operator would; ``compensated_exact_runouts_oracle`` = afterwards the plant's exact run-outs entered (a
``runout_reference`` parameter change), settled and cut again.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import replace

import numpy as np


from .cut_quality import CAMERA_VIEW_OFFSET_MM, SAMPLE_REVS
from .cutting import (EXACT_NOTE, ORACLE, SECONDARY_LOOP_GAUGE, SECTION_8_4, SETTLE_REVS, SETTLE_S,
                      TABLE_8_7_CUTTERHEAD, TABLE_8_8, _feed_for_pitch, imbalance_at_knife, static_measurement)
from .graph_runner import GraphError, _Graph
from plant_sim.truth_log import load_truth
from .graph_evaluation import (_blocks_after, _controller, _coverage_mm, _covered, _diagnoses, _evaluate,
                               _front_bearing, _measured_marks, _one_revolution, _stamp_key, _tracked_reference,
                               stretch_diagnosis, stretch_samples, true_vibration)
from .graph_specs import (IMBALANCE_RADIUS_MM, PROCESS_SPEED, camera_file, classifier_parameters, cutting_graph_nodes,
                          graph_nodes, near_lights)

__all__ = ["run_graph_cutting", "run_graph_cutting_imbalance", "run_graph_secondary_loop", "run_graph_vibration"]

MISSED_VIEW_MM = 400.0            # the table this far past a stretch and the camera has not shown it: give up
MIN_PITCH_MM, MAX_PITCH_MM = 0.5, 6.0  # secondary-loop: the mark pitch a feed gives (the corrector needs marks)
DIAGNOSIS_WAIT_S = 300.0          # wall time for defect_classifier to diagnose a stretch's profile


# ----------------------------------------------------------------------------------- evaluation


def _wait_block(g: _Graph, x_from_mm: float, what: str, pitch_mm: float, max_blocks: int = 12):
    """The first ground-truth block cut wholly after ``x_from_mm`` that the camera measured too.

    A camera that falls behind (its own process on a loaded machine) skips wood, as a real one
    would; a block it skipped is passed over for the next, up to ``max_blocks``.
    """
    obs = g.observer
    for k in range(max_blocks):
        g.spin_until(lambda: len(_blocks_after(obs.gt_quality, x_from_mm)) > k, f"{what}: cutting", 600)
        block = _blocks_after(obs.gt_quality, x_from_mm)[k]
        lo, hi = min(block.mark_left_mm), max(block.mark_right_mm)
        state = {}

        def measured():
            if _covered(obs.measured, block, pitch_mm):
                state["ok"] = True
                return True
            return obs.table_mm > hi + CAMERA_VIEW_OFFSET_MM + MISSED_VIEW_MM   # the camera is past it

        g.spin_until(measured, f"{what}: camera measuring {lo:.0f}-{hi:.0f} mm", 600)
        if state.get("ok"):
            return block
        g.say(f"  {what}: the camera skipped {lo:.0f}-{hi:.0f} mm (behind the machine); next block")
    raise GraphError(f"{what}: the camera measured none of {max_blocks} ground-truth blocks after {x_from_mm:.0f} mm "
                     f"({len(obs.measured)} measured profiles so far)")


def _settle_distance_mm(rpm: float, feed_mm_s: float) -> float:
    rev_mm = feed_mm_s * 60.0 / rpm
    return max(SETTLE_S * feed_mm_s, SETTLE_REVS * rev_mm)


def _wait_reference_active(g: _Graph, revision_ok, what: str):
    obs = g.observer
    g.spin_until(lambda: obs.status is not None and obs.status.mode == obs.status.MODE_TRACKING
                 and revision_ok(obs.status.reference_revision), what, 300)


def _wait_diagnosis(g: _Graph, lo: float, hi: float, what: str) -> dict | None:
    """defect_classifier's diagnosis of the camera's profile of [lo, hi]: the profile covering most of it so far,
    once the classifier (which diagnoses profiles in order) has answered it or a later one."""
    obs = g.observer
    over = [p for p in obs.measured_profiles if _coverage_mm(p, lo, hi) > 0]
    if not over:
        return None
    target = _stamp_key(max(over, key=lambda p: _coverage_mm(p, lo, hi)))
    g.spin_until(lambda: any(_stamp_key(d) >= target for d in obs.diagnoses),
                 f"{what}: defect_classifier diagnosing {lo:.0f}-{hi:.0f} mm", DIAGNOSIS_WAIT_S)
    return stretch_diagnosis(obs.measured_profiles, obs.diagnoses, lo, hi)


# ----------------------------------------------------------------------------------- true vibration


def _write_truth(g: _Graph, path: str) -> dict:
    """Deactivate and clean up the plant (it writes its truth log), then read the log."""
    for verb in ("deactivate", "cleanup"):
        g.transition("spindle_plant", verb)
    if not os.path.exists(path):
        raise GraphError(f"spindle_plant wrote no truth log at {path}")
    return load_truth(path)[0]


def _enter_exact_runouts(g: _Graph, head) -> int:
    """The operator enters the plant's exact run-outs (a ``runout_reference`` parameter change); the revision
    of the static reference that carries them, once it is on the topic."""
    obs = g.observer
    before = max((r.revision for r in obs.references), default=0)
    exact = [float(v) for v in head.runout_um]
    g.set_parameters("runout_reference", runouts_um=exact)

    def published():
        return any(r.revision > before and r.source == r.SOURCE_STATIC and len(r.runout_um) == len(exact)
                   and np.allclose(r.runout_um, exact) for r in obs.references)
    g.spin_until(published, "exact run-outs: waiting for the new reference", 60)
    return max(r.revision for r in obs.references if r.source == r.SOURCE_STATIC)


def run_graph_cutting(rpm: float = 1000.0, seed: int = 0, processes: bool = False, progress: bool = False) -> dict:
    """``cutting`` (Table 8.7 cutterhead, 2 mm pitch) through the whole graph: uncompensated, compensated with the
    dial gauge's run-outs, then with the exact ones (the oracle)."""
    head = TABLE_8_7_CUTTERHEAD
    feed = _feed_for_pitch(rpm, head.knives)
    pitch = feed / (head.knives * rpm / 60.0)
    static = static_measurement(head, seed)
    g = _Graph(cutting_graph_nodes(rpm, seed, processes), processes, progress)
    try:
        out = {"rpm": rpm, "feed_mm_s": feed, "pitch_mm": pitch, "knives": head.knives,
               "graph": "processes" if processes else "in-process", "nodes": [s.executable for s in g.specs],
               "true_runout_um": list(head.runout_um), "static_measurement": static,
               "reference_um": list(static["measured_runout_um"])}
        obs = g.observer
        g.say(f"cutting {rpm:g} rpm through the graph ({out['graph']}): uncompensated (controller not identified: 0 V)")
        g.spin_until(lambda: obs.feed is not None and abs(obs.feed.speed_mm_s - feed) < 1e-6 * feed + 1e-9,
                     "feed table reaching speed", 120)
        unc = _wait_block(g, obs.table_mm + 0.3 * feed, "uncompensated", pitch)
        out["identify"] = g.identify()
        _wait_reference_active(g, lambda r: r >= 1, "compensated: waiting for the reference to switch in")
        g.say("  compensated (dial-gauge run-outs): settling")
        comp = _wait_block(g, obs.table_mm + _settle_distance_mm(rpm, feed), "compensated", pitch)
        comp_controller = _controller(obs)
        out["_one_revolution"] = _one_revolution(obs, obs.references[-1] if obs.references else None, rpm)
        exact_rev = _enter_exact_runouts(g, head)          # no gauge gives them: the oracle
        _wait_reference_active(g, lambda r: r == exact_rev, "exact run-outs (oracle): waiting for the switch")
        g.say("  compensated (exact run-outs, oracle): settling")
        oracle = _wait_block(g, obs.table_mm + _settle_distance_mm(rpm, feed), "exact run-outs (oracle)", pitch)
        out["uncompensated"] = _evaluate(unc, obs, head.knives, pitch)
        out["compensated"] = _evaluate(comp, obs, head.knives, pitch)
        out["compensated"]["controller"] = comp_controller
        out[ORACLE] = _evaluate(oracle, obs, head.knives, pitch)
        out[ORACLE]["controller"] = _controller(obs)
        out[ORACLE].update({"reference_um": list(head.runout_um), "reference_revision": exact_rev,
                            "note": f"{EXACT_NOTE}; the gap to 'compensated' is what the secondary loop can "
                                    "still gain"})
        for key in ("uncompensated", "compensated", ORACLE):
            out[key]["diagnosis"] = _diagnoses(obs, *out[key]["window_mm"])
        out["thesis"] = {"table": "8.8", **TABLE_8_8.get(int(round(rpm)), {})}
        out["sample_revolutions"] = SAMPLE_REVS
        out["simulated_s"] = obs.samples / 1000.0
        out["wall_s"] = time.monotonic() - g.started
        return out
    finally:
        g.close()


def run_graph_cutting_imbalance(rpm: float = 1500.0, seed: int = 0, processes: bool = False,
                                progress: bool = False) -> dict:
    """``cutting-imbalance`` (section 8.4: Table 8.7 cutterhead, 4060 g mm at knife 4's angle, 1500 rpm, 200 mm/s)
    through the whole graph: uncompensated (controller not identified: 0 V), then compensated with the dial
    gauge's run-outs and the controller's imbalance cancellation.  Each cut: eq. 8.2 as ``run_graph_cutting``,
    defect_classifier's diagnosis of the camera's profile of the stretch (``stretch_diagnosis``) and beside it
    the true vibration of the cutterhead over the stretch (the plant's ground truth, ``true_vibration``)."""
    head = TABLE_8_7_CUTTERHEAD
    moment = SECTION_8_4["imbalance_g_mm"]
    mass = imbalance_at_knife(head, 3, moment, IMBALANCE_RADIUS_MM)[0]
    feed = SECTION_8_4["feed_mm_s"] if abs(rpm - SECTION_8_4["rpm"]) < 1e-9 else _feed_for_pitch(rpm, head.knives)
    pitch = feed / (head.knives * rpm / 60.0)
    static = static_measurement(head, seed)
    with tempfile.TemporaryDirectory(prefix="planer-graph-") as tmp:
        truth_path = os.path.join(tmp, "truth.npz")
        g = _Graph(graph_nodes(rpm, feed, static["measured_runout_um"], seed,
                               max_speed=PROCESS_SPEED if processes else 0.0, imbalance_g_mm=moment,
                               imbalance_angle_rad=mass.angle_rad, truth_log_path=truth_path,
                               classifier_params=classifier_parameters(static, head.reference_knife)),
                   processes, progress)
        try:
            obs = g.observer
            out = {"rpm": rpm, "feed_mm_s": feed, "pitch_mm": pitch, "knives": head.knives,
                   "graph": "processes" if processes else "in-process", "nodes": [s.executable for s in g.specs],
                   "imbalance_g_mm": moment, "imbalance_angle_rad": mass.angle_rad,
                   "true_runout_um": list(head.runout_um), "static_measurement": static,
                   "reference_um": list(static["measured_runout_um"])}
            g.say(f"cutting-imbalance {rpm:g} rpm, {moment:g} g mm through the graph ({out['graph']}): "
                  "uncompensated (controller not identified: 0 V)")
            g.spin_until(lambda: obs.feed is not None and abs(obs.feed.speed_mm_s - feed) < 1e-6 * feed + 1e-9,
                         "feed table reaching speed", 120)
            cuts = {}
            block = _wait_block(g, obs.table_mm + 0.3 * feed, "uncompensated", pitch)
            cuts["uncompensated"] = (block, None, {})
            out["identify"] = g.identify()
            _wait_reference_active(g, lambda r: r >= 1, "compensated: waiting for the reference to switch in")
            g.say("  compensated (dial-gauge run-outs, imbalance cancellation): settling")
            block = _wait_block(g, obs.table_mm + _settle_distance_mm(rpm, feed), "compensated", pitch)
            cuts["compensated"] = (block, _tracked_reference(obs), _controller(obs))
            for key, (block, reference, controller) in cuts.items():
                ev = _evaluate(block, obs, head.knives, pitch)
                lo, hi = ev["window_mm"]
                ev["diagnosis"] = _wait_diagnosis(g, lo, hi, key)
                ev["_stretch"] = stretch_samples(obs.feed_log, lo, hi)
                ev["_reference"] = reference
                if controller:
                    ev["controller"] = controller
                out[key] = ev
            out["simulated_s"] = obs.samples / 1000.0
            rec = _write_truth(g, truth_path)
        finally:
            g.close()
    for key in cuts:
        ev = out[key]
        ev.update(true_vibration(rec, *ev.pop("_stretch"), ev.pop("_reference"), rpm))
    out["thesis"] = {"section": "8.4", **{k: SECTION_8_4[k] for k in ("uncompensated_sd_mm", "compensated_sd_mm",
                                                                        "vibration_um", "residual_vibration_um")}}
    out["sample_revolutions"] = SAMPLE_REVS
    out["wall_s"] = time.monotonic() - g.started
    return out


def run_graph_secondary_loop(rpm: float = 1000.0, seed: int = 0, processes: bool = False, progress: bool = False,
                             max_passes: int = 5, static_error_um: float = SECONDARY_LOOP_GAUGE.error_um,
                             static_missing: bool = False, feed_mm_s: float | None = None,
                             light_distance_mm: float | None = None, flats: bool = False) -> dict:
    """``secondary-loop`` through the graph: runout_corrector closes the loop on the camera's marks.

    ``feed_mm_s``: the feed (None: a 2 mm pitch, 133 mm/s at 1000 rpm); the pitch follows (eq. 3.1), and above
    about 1 m/s the camera is the 128-row strobed set-up (``camera_file``).

    Static run-outs measured with the dial gauge at a +-``static_error_um`` setting error (the same seeded
    draw as the in-process scenario); a pass = one estimate of the corrector (its /diagnostics report); afterwards the
    operator's exact run-outs (a ``runout_reference`` parameter change) for comparison.
    ``static_missing``: no static measurement (all 0); the step limit then sets how many passes it takes.
    ``light_distance_mm``: point lights that far from the field centre (``near_lights``), ``flats``: with flats.
    """
    import json

    from planer_tools.surface_stats import width_sd_mm
    head = TABLE_8_7_CUTTERHEAD
    feed = _feed_for_pitch(rpm, head.knives) if feed_mm_s is None else float(feed_mm_s)
    pitch = feed / (head.knives * rpm / 60.0)
    if not (math.isfinite(pitch) and MIN_PITCH_MM <= pitch <= MAX_PITCH_MM):
        raise ValueError(f"secondary-loop: feed {feed:g} mm/s at {rpm:g} rpm with {head.knives} knives is a "
                         f"{pitch:g} mm pitch; expected {MIN_PITCH_MM:g}..{MAX_PITCH_MM:g} mm")
    if static_missing:      # section 8.4's other case: no static measurement at all, the loop starts from 0
        measured_static, static_error_um = [0.0] * head.knives, math.nan
        static = {"instrument": "none", "measured_runout_um": measured_static, "true_runout_um": list(head.runout_um)}
    else:                   # as the in-process scenario
        static = static_measurement(head, seed, replace(SECONDARY_LOOP_GAUGE, error_um=static_error_um))
        measured_static = list(static["measured_runout_um"])
    flats_dir = tempfile.TemporaryDirectory(prefix="planer-flats-") if light_distance_mm and flats else None
    lights = None if light_distance_mm is None else near_lights(light_distance_mm, feed, seed,
                                                                flats_dir.name if flats_dir else None)
    g = _Graph(graph_nodes(rpm, feed, measured_static, seed, corrector=True,
                           max_speed=PROCESS_SPEED if processes else 0.0, lights=lights), processes, progress)
    try:
        obs = g.observer
        out = {"rpm": rpm, "feed_mm_s": feed, "pitch_mm": pitch, "camera_file": camera_file(feed),
               "static_error_um": static_error_um,
               "lights": "collimated" if lights is None else lights["dps_pipeline"]["light_positions_mm"],
               "light_distance_mm": light_distance_mm, "flats": bool(flats_dir),
               "true_runout_um": list(head.runout_um), "measured_static_runout_um": measured_static,
               "static_measurement": static, "graph": "processes" if processes else "in-process",
               "nodes": [s.executable for s in g.specs]}
        g.say(f"secondary loop {rpm:g} rpm through the graph ({out['graph']})")
        out["identify"] = g.identify()
        passes, converged = [], False

        def corrector_passes():
            return int(obs.corrector.get("passes", "0"))

        while len(passes) < max_passes:
            n = len(passes)
            g.spin_until(lambda: corrector_passes() > n and "last_pass_revision" in obs.corrector,
                         f"pass {n + 1}: settling and measuring", 900)
            c = {k: json.loads(v) for k, v in obs.corrector.items()
                 if k.startswith("last_") and k != "last_reason"}           # the last pass, as JSON
            lo, hi = c["last_window_mm"]
            reference = c["last_pass_reference_um"]
            residual = max(abs(e - r) for e, r in zip(head.runout_um, reference))
            blocks = [q for q in obs.gt_quality if len(q.mark_left_mm) and min(q.mark_left_mm) >= lo - pitch
                      and max(q.mark_right_mm) <= hi + pitch]
            cam = _measured_marks(obs.measured, lo, hi, 0.5 * pitch)
            revs = (hi - lo) / (feed * 60.0 / rpm)
            passes.append({"pass": n + 1, "revision": c["last_pass_revision"], "reference_um": reference,
                           "residual_runout_um": residual,
                           "width_sd_mm": float(np.mean([b.width_sd_mm for b in blocks])) if blocks else math.nan,
                           "measured_width_sd_mm": width_sd_mm([m[3] for m in cam], pitch,
                                                               int(round(revs)) * head.knives),
                           "ground_truth_blocks": len(blocks), "estimate_um": c["last_estimate_um"],
                           "marks": c["last_marks"], "applied": c["last_applied"], "update": c["last_update"],
                           "new_reference_um": c["last_new_reference_um"], "window_mm": [lo, hi]})
            g.say(f"  pass {n + 1}: residual {residual:.3f} um, width SD {passes[-1]['width_sd_mm']:.4f} mm, "
                  f"estimate {c['last_estimate_um']} um: {c['last_update']}")
            if c["last_converged"]:
                converged = True
                break
        exact_rev = _enter_exact_runouts(g, head)          # the `cutting` result the loop should reach (oracle)
        _wait_reference_active(g, lambda r: r == exact_rev, "exact run-outs: waiting for the switch")
        x_settled = obs.table_mm + _settle_distance_mm(rpm, feed)
        block = _wait_block(g, x_settled, "exact run-outs", pitch)
        exact = _evaluate(block, obs, head.knives, pitch)
        # as the passes (their two blocks of the corrector's six revolutions): the mean of two blocks
        g.spin_until(lambda: len(_blocks_after(obs.gt_quality, min(block.mark_left_mm))) >= 2,
                     "exact run-outs: a second block", 600)
        pair = _blocks_after(obs.gt_quality, min(block.mark_left_mm))[:2]
        exact["width_sd_mm"] = float(np.mean([b.width_sd_mm for b in pair]))
        out.update({"passes": passes, "converged": converged, "passes_run": len(passes),
                    "final_residual_runout_um": passes[-1]["residual_runout_um"] if passes else math.nan,
                    "final_width_sd_mm": passes[-1]["width_sd_mm"] if passes else math.nan,
                    "exact_reference": {"revision": exact_rev, "width_sd_mm": exact["width_sd_mm"],
                                        "measured_width_sd_mm": exact["measured"]["width_sd_mm"],
                                        "note": EXACT_NOTE}})
        out["simulated_s"] = obs.samples / 1000.0
        out["wall_s"] = time.monotonic() - g.started
        if obs.pipeline_status is not None:
            out["pipeline_diagnostic"] = {"level": obs.pipeline_status[0], "message": obs.pipeline_status[1]}
        return out
    finally:
        g.close()
        if flats_dir is not None:
            flats_dir.cleanup()


def run_graph_vibration(controlled: bool, rpm: float = 3000.0, feed_mm_s: float = 200.0, imbalance_g_mm: float = 735.0,
                        samples_n: int = 4000, seed: int = 0, processes: bool = False, progress: bool = False) -> dict:
    """Imbalance vibration with (lqg_controller, identified through Identify) or without cancellation
    (zero_controller): the once-per-revolution amplitude of the probes' position over the last 1000 samples of
    ``samples_n`` after identification, and the surface cut then: defect_classifier's diagnosis of the camera's
    profile of that stretch beside the cutterhead's true vibration there (the plant's ground truth).

    Imbalance vibration only, as the lock-step ``imbalance`` scenario (Table 8.3: 735 g mm, zero reference):
    ``runout_reference`` publishes a zero run-out reference (``runout_reference_um``), so the controller cancels
    the imbalance and tracks no pulses, and both sides compare the same quantity (the probes' position, nothing
    subtracted).  The plant's knives keep the Table 8.7 run-outs, uncompensated on both sides: the surface shows
    them with the imbalance (the compensated surface is ``run_graph_cutting``'s, with the dial gauge's run-outs).
    defect_classifier is given the dial gauge's readings (``cutting.static_measurement``, seeded by ``seed``) as the
    knives' measured run-outs (``classifier_parameters``), so it removes them from the marks although the
    controller compensates none.  No exact run-out (an oracle) enters.
    """
    head = TABLE_8_7_CUTTERHEAD
    pitch = feed_mm_s / (head.knives * rpm / 60.0)
    zero = [0.0] * head.knives            # imbalance vibration only: no run-out compensation
    static = static_measurement(head, seed)   # the dial gauge's readings: the classifier's, not the controller's
    with tempfile.TemporaryDirectory(prefix="planer-graph-") as tmp:
        truth_path = os.path.join(tmp, "truth.npz")
        g = _Graph(graph_nodes(rpm, feed_mm_s, zero, seed, max_speed=PROCESS_SPEED if processes else 0.0,
                               imbalance_g_mm=imbalance_g_mm, controller="lqg" if controlled else "zero",
                               truth_log_path=truth_path,
                               classifier_params=classifier_parameters(static, head.reference_knife)),
                   processes, progress)
        try:
            obs = g.observer
            out = {"nodes": [s.executable for s in g.specs],
                   "runout_reference_um": zero if controlled else None, "true_runout_um": list(head.runout_um),
                   "static_measurement": static,
                   "reference": ("zero run-out reference: imbalance vibration only, as the lock-step imbalance "
                                 "scenario; the knives' run-outs left uncompensated" if controlled
                                 else "none (zero_controller, 0 V); the knives' run-outs uncompensated")}
            if controlled:
                out["identification"] = g.identify()
            begin = obs.samples
            g.spin_until(lambda: obs.feed is not None and obs.samples > begin, "first samples", 120)
            g.spin_until(lambda: obs.samples >= begin + samples_n - 1000, "cutting", 600)
            x_window = obs.table_mm            # the wood cut while the vibration below is measured
            g.spin_until(lambda: obs.samples >= begin + samples_n, "cutting", 600)
            reference = obs.references[-1] if (controlled and obs.references) else None
            rows = [s for s in obs.last_samples if s[5]][-1000:]
            ang, y, ref = _front_bearing(rows, reference, rpm)
            vib = y - ref                      # a zero reference: ref is 0 (pulses would be wanted motion)
            vib -= np.mean(vib)
            out["front_bearing_amplitude_um"] = float(abs(2.0 * np.mean(vib * np.exp(-1j * ang))))   # once per rev
            out["_curve"] = (np.degrees(ang), vib)
            out["simulated_s"] = obs.samples / 1000.0
            out["x_real_time"] = out["simulated_s"] / (time.monotonic() - g.started)
            block = _wait_block(g, x_window, "camera catching up", pitch)
            out.update(_evaluate(block, obs, head.knives, pitch))
            lo, hi = out["window_mm"]
            out["diagnosis"] = _wait_diagnosis(g, lo, hi, "diagnosis")
            stretch = stretch_samples(obs.feed_log, lo, hi)
            tracked = _tracked_reference(obs) if controlled else None
            rec = _write_truth(g, truth_path)
        finally:
            g.close()
    out.update(true_vibration(rec, *stretch, tracked, rpm))
    return out
