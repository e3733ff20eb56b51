"""The machine's graph as node specifications: which nodes a graph scenario starts, with which parameters.

``graph_nodes`` is the one list (plant in lock-step, reference, controller, camera, pipeline, classifier,
optionally the secondary loop's corrector) that ``machine_graph``'s scenarios, ``realtime``, the heads, the
soak and ``launch/machine.launch.py`` start; ``camera_file`` picks the camera's parameter file whose rows read
out fast enough for the feed; ``near_lights`` the near-light camera's extra parameters.
"""
from __future__ import annotations

import os


from plant_sim.feed_table import ABSOLUTE_MAX_FEED_MM_S

from .cut_quality import SAMPLE_REVS, _camera_setup
from .cutting import (SETTLE_REVS, TABLE_8_7_CUTTERHEAD, _feed_for_pitch, static_measurement)
from . import machine_config
from .graph_runner import NodeSpec


IMBALANCE_RADIUS_MM = 35.0        # where an added imbalance mass sits (as cutting.imbalance_at_knife)
FRAME_TRAVEL_MM = 12.0           # table travel between frames: pairs overlap by 40 of the 52 mm view, and the
                                  # camera renders 11 frames per simulated second at 133 mm/s instead of 30
PROCESS_SPEED = 0.4               # x real time for --processes: the camera process renders 30-110 ms per frame
                                  # and needs 11 frames per simulated second
MANAGED = ("spindle_plant", "lqg_controller", "dps_camera")   # lifecycle nodes: graph_runner.bring_up arms them
TRUTH_LOG_S = 120.0               # the plant's ground-truth ring buffer: longer than any graph run here [s]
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
