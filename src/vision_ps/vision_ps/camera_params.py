"""The ``dps_camera`` node's parameters: what each means, its default, and the checks at configure.

``CAMERA_PARAMETERS`` maps each name to (default, description, declare limits); the node declares them
all read-only (they are read at configure, when the frame source is made, so a set at run time is
refused rather than ignored).  ``check_camera_parameters`` takes their values by name and returns them
checked, adding ``light_positions`` (``near_light.parse_light_positions``), or raises a ValueError that
names the parameter, the value and what was expected.  The camera set-up itself (rate against rows,
exposure, strobe, sensor timing) is checked by the frame source (``frame_sources.make_frame_source``,
``camera_setup``).  Plain Python, no rclpy.
"""
from __future__ import annotations

import math

from .albedo import SPECIES
from .camera_config import APPENDIX_A_FOV_MM
from .frame_sources import GUPPY_TIMING_US, SOURCES
from .lighting import AZIMUTHS_DEG, ZENITH_DEG, ps_azimuths_problem
from .near_light import LightGeometry, parse_light_positions

__all__ = ["CAMERA_PARAMETERS", "check_camera_parameters"]

CAMERA_PARAMETERS = {
    "source": ("sim", "'sim' (camera simulation), 'device' (OpenCV VideoCapture) or 'folder'", {}),
    "device": ("0", "device mode: VideoCapture index, URL or video file", {}),
    "folder": ("", "folder mode: directory of the images", {}),
    "encoder_csv": ("encoders.csv", "folder mode: CSV file,encoder_count,light_index (relative to folder)", {}),
    "fps": (30.0, "device/folder mode: frame rate [Hz]; sim: camera frame rate for triggering", {}),
    "species": ("beech", f"sim: wood species ({', '.join(SPECIES)})", {}),
    "exposure_s": (1e-3, "exposure time [s], 35e-6..1 (Appendix E: 35 us and up)", {"float_range": (35e-6, 1.0)}),
    "strobe_us": (0.0, "sim: light pulse inside the exposure [us] (0: light on through the exposure); blur and "
                  "signal follow the pulse", {"float_range": (0.0, 1e6)}),
    "strobe_overdrive": (1.0, "sim: strobe peak light over the continuous light, 1..100",
                         {"float_range": (1.0, 100.0)}),
    "feed_speed_mm_s": (0.0, "sim: feed speed the set-up must take pairs at, checked at configure (0: checked at "
                        "each feed speed seen, warning only)", {}),
    "mark_pitch_mm": (2.0, "sim: mark pitch the motion blur is judged against (blur <= 10 % of it)",
                      {"float_range": (0.05, 100.0)}),
    "sensor_timing_us": (list(GUPPY_TIMING_US), "sim: frame time model T = overhead + rows x line + (lines - "
                         "rows) x dump, as [overhead_us, line_us, dump_line_us, lines clocked] (default: the "
                         "Guppy PRO F-125's)", {}),
    "gain_db": (0.0, "sim: camera gain [dB], 0..24.4 (Appendix E)", {"float_range": (0.0, 24.4)}),
    "bits": (8, "ADC bits: 8 (mono8) or 12 (12-bit data in mono16)", {}),
    "seed": (0, "sim: noise and wood texture seed, >= 0", {}),
    "lights": (2, "lights cycled per trigger: 2 (PS pair) or 3 (third light for albedo)", {"int_range": (2, 3)}),
    "zenith_deg": (ZENITH_DEG, "light zenith angle [deg]", {}),
    "azimuths_deg": (list(AZIMUTHS_DEG), "light azimuths from image +x [deg], per light", {}),
    "light_positions_mm": ("collimated", "sim: 'collimated' or each light's x,y,z [mm] in the camera frame on the "
                           "surface, ';' between (near_light)", {}),
    "led_falloff_exponent": (0.0, "sim, with light_positions_mm: the LEDs' fall-off m of cos^m about their axis "
                             "(aimed at the field centre), 0..50", {"float_range": (0.0, 50.0)}),
    "cutterhead_offset_mm": (100.0, "sim: table travel from the cutterhead axis to the camera axis (downstream) "
                             "[mm], as dps_pipeline's", {}),
    "width_px": (1292, "image width [px] (columns along the feed), 16..8192", {"int_range": (16, 8192)}),
    "height_px": (964, "image height [px], 16..8192", {"int_range": (16, 8192)}),
    "fov_mm": (APPENDIX_A_FOV_MM, "field of view along the columns [mm] (px/mm = width/fov)", {}),
    "trigger_step_counts": (0, "sim: encoder counts between triggers (0 = fewest for the frame rate)", {}),
    "max_frames": (0, "stop after this many frames (0 = unlimited)", {}),
}


def check_camera_parameters(p: dict) -> dict:
    """``p`` (the parameters' values by name) checked, with ``light_positions`` added; raises ValueError."""
    if p["source"] not in SOURCES:
        raise ValueError(f"parameter source = {p['source']!r}: expected one of {SOURCES}")
    if p["species"].lower() not in SPECIES:
        raise ValueError(f"parameter species = {p['species']!r}: expected one of {tuple(SPECIES)}")
    if p["bits"] not in (8, 12):
        raise ValueError(f"parameter bits = {p['bits']}: expected 8 or 12")
    if len(p["azimuths_deg"]) < p["lights"]:
        raise ValueError(f"parameter azimuths_deg has {len(p['azimuths_deg'])} entries: expected one per "
                         f"light ({p['lights']})")
    if not 0 < p["zenith_deg"] < 90:
        raise ValueError(f"parameter zenith_deg = {p['zenith_deg']}: expected 0 < zenith < 90 deg")
    if problem := ps_azimuths_problem(p["azimuths_deg"]):
        raise ValueError(f"parameter azimuths_deg = {problem}")
    positions = parse_light_positions(p["light_positions_mm"], p["lights"], "parameter light_positions_mm")
    if problem := LightGeometry(p["zenith_deg"], tuple(p["azimuths_deg"]), positions).problem():
        raise ValueError(f"parameter light_positions_mm: {problem}")
    p["light_positions"] = positions
    for name, most in (("fps", 1000.0), ("fov_mm", 2000.0), ("cutterhead_offset_mm", 5000.0)):
        if not (math.isfinite(p[name]) and 0 < p[name] <= most):
            raise ValueError(f"parameter {name} = {p[name]}: expected 0 < value <= {most:g}")
    if not (math.isfinite(p["feed_speed_mm_s"]) and 0 <= p["feed_speed_mm_s"] <= 10000):
        raise ValueError(f"parameter feed_speed_mm_s = {p['feed_speed_mm_s']}: expected 0..10000 (0: not checked "
                         "at configure)")
    for name in ("max_frames", "trigger_step_counts", "seed"):
        if p[name] < 0:
            raise ValueError(f"parameter {name} = {p[name]}: expected >= 0")
    half_view = p["fov_mm"] / 2.0
    if p["source"] == "sim" and not p["cutterhead_offset_mm"] > half_view:
        raise ValueError(f"parameter cutterhead_offset_mm = {p['cutterhead_offset_mm']}: expected > {half_view:g} mm "
                         "(half the field of view: the camera must look at cut surface only)")
    return p
