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

from plant_sim.feed_table import ABSOLUTE_MAX_FEED_MM_S
from vision_ps.correction_cycle import same_mark
from planer_tools.machine_facts import TWO_PI

from .cutting import (CAMERA_VIEW_OFFSET_MM, EXACT_NOTE, ORACLE, SAMPLE_REVS, SECONDARY_LOOP_GAUGE, SECTION_8_4,
                      SETTLE_REVS, SETTLE_S, TABLE_8_7_CUTTERHEAD, TABLE_8_8, _camera_setup, _feed_for_pitch,
                      imbalance_at_knife, static_measurement)
from . import machine_config
from .graph_runner import GraphError, NodeSpec, _Graph
from .quality import mean_width_per_knife, surface_quality
from .truth_log import load_truth

__all__ = ["NodeSpec", "graph_nodes", "camera_file", "cutting_graph_nodes", "run_graph_cutting",
           "run_graph_cutting_imbalance", "run_graph_secondary_loop", "run_graph_vibration", "GraphError",
           "classifier_parameters", "diagnosis_fields", "stretch_diagnosis", "stretch_samples", "once_per_rev_um",
           "true_vibration"]

IMBALANCE_RADIUS_MM = 35.0        # where an added imbalance mass sits (as cutting.imbalance_at_knife)
FRAME_TRAVEL_MM = 12.0           # table travel between frames: pairs overlap by 40 of the 52 mm view, and the
                                  # camera renders 11 frames per simulated second at 133 mm/s instead of 30
PROCESS_SPEED = 0.4               # x real time for --processes: the camera process renders 30-110 ms per frame
                                  # and needs 11 frames per simulated second
MANAGED = ("spindle_plant", "lqg_controller", "dps_camera")   # lifecycle nodes: graph_runner.bring_up arms them
MISSED_VIEW_MM = 400.0            # the table this far past a stretch and the camera has not shown it: give up
TRUTH_LOG_S = 120.0               # the plant's ground-truth ring buffer: longer than any graph run here [s]
MIN_PITCH_MM, MAX_PITCH_MM = 0.5, 6.0  # secondary-loop: the mark pitch a feed gives (the corrector needs marks)
DIAGNOSIS_WAIT_S = 300.0          # wall time for defect_classifier to diagnose a stretch's profile
LED_FALLOFF = 1.0                 # near lights: a bare LED die radiates about cos^1 (Lambertian emitter)


def camera_file(feed_mm_s: float) -> str:
    """``config/camera.yaml`` while its rows read out fast enough for a frame every ``FRAME_TRAVEL_MM`` at
    this feed (the sensor's frame time, ``vision_ps.camera_setup``), else ``config/camera_fast.yaml``."""
    fast = float(feed_mm_s) / FRAME_TRAVEL_MM > _max_fps(machine_config.CAMERA)
    return machine_config.CAMERA_FAST if fast else machine_config.CAMERA


def _max_fps(camera: str) -> float:
    """The frame rate the Guppy PRO F-125 reaches at the rows ``camera``'s file reads out."""
    from vision_ps.camera_setup import GUPPY_PRO_F125
    rows = int(machine_config.node_parameters([machine_config.config_file(camera)], "dps_camera")["height_px"])
    return GUPPY_PRO_F125.max_fps(rows)


def graph_nodes(rpm: float, feed_mm_s: float, runouts_um, seed: int = 0, corrector: bool = False,
                max_speed: float = 0.0, imbalance_g_mm: float = 0.0, controller: str = "lqg",
                machine: str = machine_config.TABLE_8_7_MACHINE, imbalance_angle_rad: float = 0.0,
                truth_log_path: str = "", classifier_params: dict | None = None, lights: dict | None = None) -> list:
    """The node set of the cutting graph: the machine's parameter files, the camera set up for the feed.

    Every node gets ``--params-file`` ``machine`` (the cutterhead: ``config/table_8_7_machine.yaml`` by
    default) and the camera's file (``camera_file``: ``config/camera.yaml``, or ``camera_fast.yaml`` at feeds
    of about 1 m/s and more); the parameters below are the run's own (speed, feed, seed,
    exposure), given after the files as a user would on the command line.  ``launch/machine.launch.py``
    starts this same list on a ROS install.

    ``imbalance_g_mm``: added imbalance at 35 mm (0 = none) at spindle angle ``imbalance_angle_rad``;
    ``controller``: ``"lqg"`` (runout_reference + lqg_controller) or ``"zero"`` (zero_controller, 0 V: the
    machine without cancellation).  ``truth_log_path``: the plant writes its ground truth there when cleaned up
    (``TRUTH_LOG_S`` of it; '' = none).  ``classifier_params``: defect_classifier's own (``classifier_parameters``: the
    static measurement given as the knives' measured run-outs, apart from the reference the controller gets).

    ``lights``: ``near_lights``' run settings of dps_camera and dps_pipeline (None: collimated, the nodes' default).

    ``max_speed``: the lock-step plant at most this many x real time (0 = unlimited).  In one process the
    executor takes turns, so the camera keeps up by itself; as separate processes the plant would race
    ahead of the camera's rendering and the camera would miss the wood it should image.
    """
    camera = camera_file(feed_mm_s)
    files = (machine_config.config_file(machine), machine_config.config_file(camera))
    # a frame every FRAME_TRAVEL_MM, or as often as the sensor can where that is further apart (fast feeds)
    fps = min(float(feed_mm_s) / FRAME_TRAVEL_MM, _max_fps(camera))
    if camera == machine_config.CAMERA:         # continuous light: the exposure (blur) and gain follow the feed
        _, exposure_s, gain_db = _camera_setup(feed_mm_s)
        light = {"exposure_s": float(exposure_s), "gain_db": float(gain_db)}
    else:                                       # the strobe, shutter and gain are the file's
        light = {}

    def node(package, executable, factory, parameters=None):
        return NodeSpec(package, executable, factory, parameters or {}, files, managed=executable in MANAGED)
    specs = [
        node("plant_sim", "spindle_plant", "plant_sim.spindle_plant_node:SpindlePlantNode", {
            "rpm": float(rpm), "feed_speed_mm_s": float(feed_mm_s),
            "feed_max_mm_s": min(ABSOLUTE_MAX_FEED_MM_S, max(500.0, 1.25 * feed_mm_s)),
            "seed": int(seed), "surface_revs": SAMPLE_REVS,
            "lockstep_timeout_s": 2.0, "lockstep_max_speed": float(max_speed),
            "imbalance_mass_g": float(imbalance_g_mm) / IMBALANCE_RADIUS_MM,
            "imbalance_radius_mm": IMBALANCE_RADIUS_MM,
            **({"imbalance_angle_rad": float(imbalance_angle_rad)} if imbalance_angle_rad else {}),
            **({"truth_log_path": truth_log_path, "truth_log_s": TRUTH_LOG_S} if truth_log_path else {})}),
        node("vision_ps", "dps_camera", "vision_ps.camera_node:DpsCameraNode", {
            "seed": int(seed) + 1, **light, "fps": fps, "feed_speed_mm_s": float(feed_mm_s),
            **(lights or {}).get("dps_camera", {})}),
        node("vision_ps", "dps_pipeline", "vision_ps.pipeline_node:DpsPipelineNode",
             dict((lights or {}).get("dps_pipeline", {}))),
        node("defect_analysis", "defect_classifier", "defect_analysis.classifier_node:DefectClassifierNode",
             {"source": "measured", **(classifier_params or {})}),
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


def near_lights(distance_mm: float, feed_mm_s: float, seed: int, flats_dir: str | None,
                falloff: float = LED_FALLOFF) -> dict:
    """Run settings for point lights ``distance_mm`` from the field centre (at the nodes' zenith and azimuths): the
    camera renders them (LEDs with a cos^``falloff`` fall-off), the pipeline solves with their positions; with
    ``flats_dir`` the flats of the simulated camera are taken first (``vision_ps.flat_sim``: a white target, the
    pairs' exposure and gain, the camera's sensor) and written there for the pipeline."""
    from vision_ps import camera_sim as cs
    from vision_ps.flat_field import save_flat
    from vision_ps.flat_sim import simulated_flats
    from vision_ps.frame_sources import sim_camera_seed
    from vision_ps.near_light import format_positions, positions_at_distance
    positions = positions_at_distance(distance_mm, cs.ZENITH_DEG, cs.AZIMUTHS_DEG)
    text = format_positions(positions)
    out = {"dps_camera": {"light_positions_mm": text, "led_falloff_exponent": float(falloff)},
           "dps_pipeline": {"light_positions_mm": text}}
    if flats_dir is None:
        return out
    camera = camera_file(feed_mm_s)
    given = machine_config.node_parameters([machine_config.config_file(camera)], "dps_camera")
    if camera == machine_config.CAMERA:
        _, exposure_s, gain_db = _camera_setup(feed_mm_s)
        strobe = {}
    else:
        exposure_s, gain_db = given["exposure_s"], given["gain_db"]
        strobe = {"strobe_us": given["strobe_us"], "strobe_overdrive": given["strobe_overdrive"]}
    cam = cs.CameraConfig(height_px=int(given["height_px"]), bits=int(given["bits"]), exposure_us=exposure_s * 1e6,
                          **strobe)
    lights = cs.LightConfig(positions_mm=positions, falloff_exponent=float(falloff))
    for k, flat in enumerate(simulated_flats(cam, lights, exposure_s=exposure_s, gain_db=gain_db,
                                             camera_seed=sim_camera_seed(int(seed) + 1), noise_seed=int(seed))):
        path = os.path.join(flats_dir, f"flat{k + 1}.npz")
        save_flat(path, flat)
        out["dps_pipeline"][f"flat{k + 1}"] = path
    return out


def classifier_parameters(static: dict, reference_knife: int = 0) -> dict:
    """defect_classifier's parameters for a static run-out measurement (``cutting.static_measurement``'s dict):
    the readings, what read them (instrument, graduation, setting error, seed), the knife they are relative to
    and the bound of their error per knife (``dial_gauge.DialGauge.max_error_um``); and the probes of
    /spindle/sample demodulated by the classifier itself (``probe_samples``), so that a graph without a
    controller status (zero_controller, or before identification) still has the probes' estimate."""
    source = (f"{static['instrument']}, {static['resolution_um']:g} um graduation, +-{static['error_um']:g} um setting "
              f"error, seed {static['seed']}")
    return {"measured_runouts_um": [float(v) for v in static["measured_runout_um"]],
            "measured_runouts_source": source, "measured_reference_knife": int(reference_knife),
            "runout_error_um": float(static["max_error_um"]), "probe_samples": True}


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


def _diagnoses(obs, lo: float, hi: float) -> list:
    """defect_classifier's diagnoses of the camera profiles overlapping [lo, hi] (matched by header stamp)."""
    stamps = {_stamp_key(p) for p in obs.measured_profiles if _extent_mm(p)[1] >= lo and _extent_mm(p)[0] <= hi}
    return [diagnosis_fields(d) for d in obs.diagnoses if _stamp_key(d) in stamps]


# ----------------------------------------------------------------------------------- true vibration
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
    ground truth (``truth_log.load_truth``): its height minus the run-out reference it tracks there (the pulses are
    wanted motion; none before identification)."""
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


def cutting_graph_nodes(rpm: float = 1000.0, seed: int = 0, processes: bool = True, corrector: bool = False,
                        controller: str = "lqg") -> list:
    """The nodes of ``cutting`` (Table 8.7 cutterhead, 2 mm pitch): what ``run_graph_cutting`` starts and
    ``launch/machine.launch.py`` launches.  runout_reference gets the dial gauge's reading (the seeded
    draw of ``cutting.static_measurement``); ``processes``: one process per node (the plant paced for the
    camera's rendering, ``PROCESS_SPEED``)."""
    head = TABLE_8_7_CUTTERHEAD
    static = static_measurement(head, seed)
    return graph_nodes(rpm, _feed_for_pitch(rpm, head.knives), static["measured_runout_um"], seed, corrector=corrector,
                       max_speed=PROCESS_SPEED if processes else 0.0, controller=controller,
                       classifier_params=classifier_parameters(static, head.reference_knife))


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
