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
import time
from dataclasses import replace

import numpy as np

from vision_ps.correction_cycle import same_mark

from .cutting import (CAMERA_VIEW_OFFSET_MM, EXACT_NOTE, ORACLE, SAMPLE_REVS, SECONDARY_LOOP_GAUGE,
                      SETTLE_REVS, SETTLE_S, TABLE_8_7_CUTTERHEAD, TABLE_8_8, _camera_setup, _feed_for_pitch,
                      static_measurement)
from . import machine_config
from .graph_runner import GraphError, NodeSpec, _Graph
from .quality import mean_width_per_knife, surface_quality

__all__ = ["NodeSpec", "graph_nodes", "cutting_graph_nodes", "run_graph_cutting", "run_graph_secondary_loop",
           "run_graph_vibration", "GraphError"]

IMBALANCE_RADIUS_MM = 35.0        # where an added imbalance mass sits (as cutting.imbalance_at_knife)
FRAME_TRAVEL_MM = 12.0           # table travel between frames: pairs overlap by 40 of the 52 mm view, and the
                                  # camera renders 11 frames per simulated second at 133 mm/s instead of 30
PROCESS_SPEED = 0.4               # x real time for --processes: the camera process renders 30-110 ms per frame
                                  # and needs 11 frames per simulated second
MANAGED = ("spindle_plant", "lqg_controller", "dps_camera")   # lifecycle nodes: graph_runner.bring_up arms them
MISSED_VIEW_MM = 400.0            # the table this far past a stretch and the camera has not shown it: give up


def graph_nodes(rpm: float, feed_mm_s: float, runouts_um, seed: int = 0, corrector: bool = False,
                max_speed: float = 0.0, imbalance_g_mm: float = 0.0, controller: str = "lqg",
                machine: str = machine_config.TABLE_8_7_MACHINE) -> list:
    """The node set of the cutting graph: the machine's parameter files, the camera set up for the feed.

    Every node gets ``--params-file`` ``machine`` (the cutterhead: ``config/table_8_7_machine.yaml`` by
    default) and ``config/camera.yaml``; the parameters below are the run's own (speed, feed, seed,
    exposure), given after the files as a user would on the command line.  ``launch/machine.launch.py``
    starts this same list on a ROS install.

    ``imbalance_g_mm``: added imbalance at 35 mm (0 = none); ``controller``: ``"lqg"`` (runout_reference +
    lqg_controller) or ``"zero"`` (zero_controller, 0 V: the machine without cancellation).

    ``max_speed``: the lock-step plant at most this many x real time (0 = unlimited).  In one process the
    executor takes turns, so the camera keeps up by itself; as separate processes the plant would race
    ahead of the camera's rendering and the camera would miss the wood it should image.
    """
    files = (machine_config.config_file(machine), machine_config.config_file(machine_config.CAMERA))
    _, exposure_s, gain_db = _camera_setup(feed_mm_s)

    def node(package, executable, factory, parameters=None):
        return NodeSpec(package, executable, factory, parameters or {}, files, managed=executable in MANAGED)
    specs = [
        node("plant_sim", "spindle_plant", "plant_sim.spindle_plant_node:SpindlePlantNode", {
            "rpm": float(rpm), "feed_speed_mm_s": float(feed_mm_s), "feed_max_mm_s": max(500.0, 1.25 * feed_mm_s),
            "seed": int(seed), "surface_revs": SAMPLE_REVS,
            "lockstep_timeout_s": 2.0, "lockstep_max_speed": float(max_speed),
            "imbalance_mass_g": float(imbalance_g_mm) / IMBALANCE_RADIUS_MM,
            "imbalance_radius_mm": IMBALANCE_RADIUS_MM}),
        node("vision_ps", "dps_camera", "vision_ps.camera_node:DpsCameraNode", {
            "seed": int(seed) + 1, "exposure_s": float(exposure_s), "gain_db": float(gain_db),
            "fps": float(feed_mm_s) / FRAME_TRAVEL_MM}),
        node("vision_ps", "dps_pipeline", "vision_ps.pipeline_node:DpsPipelineNode"),
        node("defect_analysis", "defect_classifier", "defect_analysis.classifier_node:DefectClassifierNode",
             {"source": "measured"}),
    ]
    if controller == "lqg":
        specs[1:1] = [
            node("spindle_control", "runout_reference", "spindle_control.runout_reference_node:RunoutReferenceNode",
                 {"runouts_um": [float(v) for v in runouts_um]}),
            node("spindle_control", "lqg_controller", "spindle_control.lqg_controller_node:LqgControllerNode",
                 {"rpm": float(rpm), "watchdog_clock": "none"})]
    elif controller == "zero":
        specs.insert(1, node("plant_sim", "zero_controller", "plant_sim.zero_controller_node:ZeroControllerNode"))
    else:
        raise ValueError(f"controller = {controller!r}: expected 'lqg' or 'zero'")
    if corrector:
        specs.append(node("vision_ps", "runout_corrector", "vision_ps.runout_corrector_node:RunoutCorrectorNode", {
            "settle_revolutions": float(SETTLE_REVS), "sample_revolutions": 2.0 * SAMPLE_REVS}))
    return specs


# ----------------------------------------------------------------------------------- evaluation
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


def _diagnoses(obs, lo: float, hi: float) -> list:
    """defect_classifier's diagnoses of the camera profiles overlapping [lo, hi] (matched by header stamp)."""
    stamps = set()
    for p in obs.measured_profiles:
        x0 = p.start_position_mm
        x1 = x0 + p.sample_spacing_mm * (len(p.heights) - 1)
        if x1 >= lo and x0 <= hi:
            stamps.add((p.header.stamp.sec, p.header.stamp.nanosec))
    return [{"class": d.vibration_class, "amplitude_um": float(d.amplitude_um),
             "oscillations_per_rev": float(d.oscillations_per_rev), "confidence": float(d.confidence),
             "runout_um": [float(v) for v in d.runout_um], "notes": list(d.notes)}
            for d in obs.diagnoses if (d.header.stamp.sec, d.header.stamp.nanosec) in stamps]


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


def cutting_graph_nodes(rpm: float = 1000.0, seed: int = 0, processes: bool = True, corrector: bool = False,
                        controller: str = "lqg") -> list:
    """The nodes of ``cutting`` (Table 8.7 cutterhead, 2 mm pitch): what ``run_graph_cutting`` starts and
    ``launch/machine.launch.py`` launches.  runout_reference gets the dial gauge's reading (the seeded
    draw of ``cutting.static_measurement``); ``processes``: one process per node (the plant paced for the
    camera's rendering, ``PROCESS_SPEED``)."""
    head = TABLE_8_7_CUTTERHEAD
    static = static_measurement(head, seed)
    return graph_nodes(rpm, _feed_for_pitch(rpm, head.knives), static["measured_runout_um"], seed, corrector=corrector,
                       max_speed=PROCESS_SPEED if processes else 0.0, controller=controller)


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


def run_graph_secondary_loop(rpm: float = 1000.0, seed: int = 0, processes: bool = False, progress: bool = False,
                             max_passes: int = 5, static_error_um: float = SECONDARY_LOOP_GAUGE.error_um,
                             static_missing: bool = False) -> dict:
    """``secondary-loop`` through the graph: runout_corrector closes the loop on the camera's marks.

    Static run-outs measured with the dial gauge at a +-``static_error_um`` setting error (the same seeded
    draw as the in-process scenario); a pass = one estimate of the corrector (its /diagnostics report); afterwards the
    operator's exact run-outs (a ``runout_reference`` parameter change) for comparison.
    ``static_missing``: no static measurement (all 0); the step limit then sets how many passes it takes.
    """
    import json

    from planer_tools.surface_stats import width_sd_mm
    head = TABLE_8_7_CUTTERHEAD
    feed = _feed_for_pitch(rpm, head.knives)
    pitch = feed / (head.knives * rpm / 60.0)
    if static_missing:      # section 8.4's other case: no static measurement at all, the loop starts from 0
        measured_static, static_error_um = [0.0] * head.knives, math.nan
        static = {"instrument": "none", "measured_runout_um": measured_static, "true_runout_um": list(head.runout_um)}
    else:                   # as the in-process scenario
        static = static_measurement(head, seed, replace(SECONDARY_LOOP_GAUGE, error_um=static_error_um))
        measured_static = list(static["measured_runout_um"])
    g = _Graph(graph_nodes(rpm, feed, measured_static, seed, corrector=True,
                           max_speed=PROCESS_SPEED if processes else 0.0), processes, progress)
    try:
        obs = g.observer
        out = {"rpm": rpm, "feed_mm_s": feed, "pitch_mm": pitch, "static_error_um": static_error_um,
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
        return out
    finally:
        g.close()


def run_graph_vibration(controlled: bool, rpm: float = 3000.0, feed_mm_s: float = 200.0, imbalance_g_mm: float = 735.0,
                        samples_n: int = 4000, seed: int = 0, processes: bool = False, progress: bool = False) -> dict:
    """Imbalance vibration with (lqg_controller, identified through Identify) or without cancellation
    (zero_controller): the once-per-revolution amplitude of the probes' position over the last 1000 samples of
    ``samples_n`` after identification, and the surface cut then.

    Imbalance vibration only, as the lock-step ``imbalance`` scenario (Table 8.3: 735 g mm, zero reference):
    ``runout_reference`` publishes a zero run-out reference (``runout_reference_um``), so the controller cancels
    the imbalance and tracks no pulses, and both sides compare the same quantity (the probes' position, nothing
    subtracted).  The plant's knives keep the Table 8.7 run-outs, uncompensated on both sides: the surface shows
    them with the imbalance (the compensated surface is ``run_graph_cutting``'s, with the dial gauge's run-outs).
    No exact run-out (an oracle) enters.
    """
    head = TABLE_8_7_CUTTERHEAD
    pitch = feed_mm_s / (head.knives * rpm / 60.0)
    zero = [0.0] * head.knives            # imbalance vibration only: no run-out compensation
    g = _Graph(graph_nodes(rpm, feed_mm_s, zero, seed, max_speed=PROCESS_SPEED if processes else 0.0,
                           imbalance_g_mm=imbalance_g_mm, controller="lqg" if controlled else "zero"),
               processes, progress)
    try:
        obs = g.observer
        out = {"nodes": [s.executable for s in g.specs],
               "runout_reference_um": zero if controlled else None, "true_runout_um": list(head.runout_um),
               "reference": ("zero run-out reference: imbalance vibration only, as the lock-step imbalance scenario; "
                             "the knives' run-outs left uncompensated" if controlled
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
        diag = _diagnoses(obs, *out["window_mm"])
        out["diagnosis"] = ({k: diag[0][k] for k in ("class", "amplitude_um", "oscillations_per_rev", "notes")}
                            if diag else None)
        return out
    finally:
        g.close()
