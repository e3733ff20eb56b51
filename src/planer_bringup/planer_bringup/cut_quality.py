"""What a cut measures: the ground truth's cuttermarks and the simulated camera's over a window of revolutions.

``sample_window`` picks section 8.4's three revolutions of a cut record; ``ground_truth_quality`` is eq. 8.2
and R_max over the exact (ECAT) marks in it; ``camera_measurement`` renders the stretch as the camera's
photometric pairs (``config/camera.yaml``, as the nodes read it) and measures it with the pipeline's
``measure_pair``; ``camera_quality`` the same figures from the camera's marks.
"""
from __future__ import annotations

import math

import numpy as np



from . import machine_config
from .cut_machine import (FEED_MM_PER_COUNT, CutRecord)
from .quality import surface_quality


SAMPLE_REVS = 3                   # section 8.4: "three cutterhead revolution"
MAX_BLUR_MM = 0.05
MAX_GAIN_DB = 24.4                # Appendix E: manual gain 0-24.4 dB
_CAMERA = machine_config.node_parameters([machine_config.config_file(machine_config.CAMERA)], "dps_camera")
CAMERA_ROWS = int(_CAMERA["height_px"])                          # config/camera.yaml, as the nodes read it
CAMERA_VIEW_OFFSET_MM = float(_CAMERA["cutterhead_offset_mm"])   # camera axis downstream of the cutterhead's


def sample_window(record: CutRecord, revs: int = SAMPLE_REVS) -> tuple:
    """[lo, hi) workpiece x of ``revs`` revolutions in the middle of the cut, starting half a pitch
    before a pass of the first knife (so every pass of the window lies well inside it)."""
    x, _ = record.profile_xy()
    passes = record.passes()
    rev_mm = record.feed_mm_s * 60.0 / record.rpm
    centre = 0.5 * (x[0] + x[-1])
    k0 = passes.x_mm[passes.knife == 0]
    start = k0[np.argmin(np.abs(k0 - (centre - 0.5 * revs * rev_mm)))] - 0.5 * record.pitch_mm
    return float(start), float(start + revs * rev_mm)


def _window_marks(marks, passes, lo, hi):
    """Marks cut by the passes inside [lo, hi): (widths, knives 0-based, marks)."""
    from vision_ps.secondary_loop import match_passes
    win = passes.select(lo, hi)
    idx = match_passes(marks, win)
    keep = idx >= 0
    return marks.width_mm[keep], marks.knife[keep], win


def ground_truth_quality(record: CutRecord, window) -> dict:
    """Eq. 8.2, R_max and visible knives of the ground-truth surface over the sample length."""
    from vision_ps.secondary_loop import marks_from_surface
    lo, hi = window
    marks = marks_from_surface(record.profile.surface, record.x_offset_mm)
    widths, knives, win = _window_marks(marks, record.passes(), lo, hi)
    x, h = record.profile_xy()
    sel = (x >= lo) & (x < hi)
    out = surface_quality(widths, knives, len(win), record.pitch_mm, h[sel])
    out["_marks"] = marks
    out["_profile"] = (x[sel], h[sel] - h[sel].min())
    return out


def _camera_setup(speed_mm_s: float):
    from vision_ps import camera_sim as cs
    px_per_mm = cs.CameraConfig().px_per_mm
    cam = cs.CameraConfig(height_px=CAMERA_ROWS, bits=12, px_per_count=px_per_mm * FEED_MM_PER_COUNT)
    exposure = min(1e-3, MAX_BLUR_MM / speed_mm_s)
    gain = min(MAX_GAIN_DB, 20.0 * math.log10(1e-3 / exposure))
    return cam, exposure, gain


def camera_measurement(record: CutRecord, window, seed: int = 0, species: str = "beech") -> dict:
    """Photograph the cut surface at the feed speed, reconstruct (DPS), find and attribute the marks.

    One pair, through the camera pipeline's own core (``vision_ps.pair_pipeline.PairPipeline.measure_pair``).
    Returns the reconstructed profile in the workpiece frame, the attributed marks
    (``CutterMarks``, workpiece frame) and the pass schedule; everything measured, nothing
    taken from the ground truth except the scene the camera looks at.
    """
    from vision_ps import camera_sim as cs
    from vision_ps.pair_pipeline import Frame, PairPipeline, PipelineConfig
    from vision_ps.registration import exposure_offset_mm
    v = record.feed_mm_s
    cam, exposure, gain = _camera_setup(v)
    x, h = record.profile_xy()
    scene = cs.make_scene(x, h, camera=cam, species=species, exposure_s=exposure, gain_db=gain, seed=seed)
    sim = cs.CameraSim(scene, cam, view_offset_mm=CAMERA_VIEW_OFFSET_MM, seed=seed + 1)
    step = cs.trigger_step_counts(v, cam)
    shift = step * cam.px_per_count                                  # eq. 4.14-4.15
    width, pxmm, cx = cam.width_px, cam.px_per_mm, cam.principal[0]
    offset = exposure_offset_mm(v, exposure, cam.trigger_latency_s)
    centre_img_mm = 0.5 * (width - 1 - shift) / pxmm                 # middle of the pair's overlap
    table1 = 0.5 * (window[0] + window[1]) + CAMERA_VIEW_OFFSET_MM + (centre_img_mm - cx / pxmm)
    e1 = int(round((table1 - offset) / cam.mm_per_count))
    frames = [sim.frame(e, light, speed_mm_s=v, exposure_s=exposure, gain_db=gain)
              for e, light in ((e1, 0), (e1 + step, 1))]
    pipe = PairPipeline(PipelineConfig(width_px=cam.width_px, height_px=cam.height_px,
                                       cutterhead_offset_mm=CAMERA_VIEW_OFFSET_MM,
                                       trigger_latency_s=cam.trigger_latency_s,
                                       knife_positions_counts=tuple(record.head.knife_counts)))
    f1, f2 = (Frame(f.image, k, f.light_index, f.encoder_count, f.px_per_mm, f.exposure_s)
              for k, f in enumerate(frames))
    m = pipe.measure_pair(f1, f2, cam.px_per_count, v, record.head.radius_mm, v, record.rpm, record.pitch_mm,
                          record.table_mm, record.angle_rad)
    res = m.result
    order = np.argsort(m.x_mm)
    return {"marks": m.marks, "x_mm": m.x_mm[order], "height_um": res.height[order], "units": res.height_units,
            "scale": res.scale, "shift_px": shift, "exposure_s": exposure, "gain_db": gain,
            "mark_count": len(res.marks)}


def camera_quality(record: CutRecord, window, seed: int = 0, measurement: dict | None = None) -> dict:
    """Eq. 8.2, R_max and visible knives from the camera's measurement over the sample length."""
    meas = measurement if measurement is not None else camera_measurement(record, window, seed)
    lo, hi = window
    widths, knives, win = _window_marks(meas["marks"], record.passes(), lo, hi)
    sel = (meas["x_mm"] >= lo) & (meas["x_mm"] < hi)
    h = meas["height_um"][sel]
    out = surface_quality(widths, knives, len(win), record.pitch_mm, h)
    out["height_units"] = meas["units"]
    out["_measurement"] = meas
    out["_profile"] = (meas["x_mm"][sel], h - h.min() if h.size else h)
    return out
