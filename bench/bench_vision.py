#!/usr/bin/env python3
"""Benchmark of the dynamic photometric stereo core: reconstructed pairs per second at 1292 x 964.

Frames: a simulated moving oak sample (two-knife finish with a proud knife, 2 mm pitch) at
500 mm/s, 8-bit, as the new camera (Appendix E) delivers them.  A pair is: undistortion of both
frames for the column averages (eq. 4.11/4.12 + 4.8), registration by the encoder shift
(eq. 4.14-4.15), gradient (eq. 4.7), Frankot-Chellappa integration, form removal, and (the
"with marks" figure) cuttermarks with the absolute scale from the knife radius, eq. 8.2, R_max.
Baselines in the same run: OpenCV's full-frame undistortion (cv2.remap with fixed-point maps
from initUndistortRectifyMap) of one frame, and a plain copy of one frame.  The camera gives
30 frames/s; with alternating lights every consecutive frame pair is a PS pair, so 30 pairs/s
is real time and the aim is 300 pairs/s (10x).  One core: OpenCV and BLAS limited to 1 thread.
No timing assertions anywhere.

``fast_setups``: the same pair (with marks) at the frame size of the set-ups that take pairs at feed
speed (``camera_setup.NAMED_SETUPS``: rows x 1292 read out at a few times the thesis' rate, a 20 us
strobe), on frames simulated at that speed; every new frame makes a pair with the one before (lights
alternating), so real time is fps pairs/s and ``x_real_time_with_marks`` is pairs/s over fps.

Usage: python bench/bench_vision.py [--out FILE] [--quick]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "src" / "vision_ps"), str(ROOT / "src" / "plant_sim")]

from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface  # noqa: E402
from vision_ps import camera_setup as cset  # noqa: E402
from vision_ps import camera_sim as cs  # noqa: E402
from vision_ps import photometric as ph  # noqa: E402
from vision_ps import ps_equations as pse  # noqa: E402
from vision_ps.sample_frames import camera_for  # noqa: E402

from benchlib import emit, rate  # noqa: E402

CAMERA_FPS = 30.0
AIM_X_REAL_TIME = 10.0
SPEED_MM_S = 500.0
EXPOSURE_S = 1e-4
GAIN_DB = 20.0
FAST_SETUPS = (("roi128-110fps", 1670.0), ("roi72-140fps", 3300.0))   # set-up, feed speed it is for


def _surface():
    return resample_uniform(simulate_surface(CuttingParams((60.0, 60.003), 200.0, 3000.0), revs=60), 0.005)


def _fast_frames(setup: cset.CameraSetup, speed_mm_s: float):
    """A pair at the set-up's frame size, strobe and gain (the 1 ms light level restored), at its speed."""
    check = cset.check_setup(speed_mm_s, setup).raise_if_unworkable()
    gain_db = min(check.gain_db_needed, cset.MAX_GAIN_DB)
    cam = camera_for(setup)
    x, h = _surface()
    scene = cs.make_scene(x, h, camera=cam, species="oak", exposure_s=setup.exposure_us * 1e-6,
                          gain_db=gain_db, seed=1)
    sim = cs.CameraSim(scene, cam, seed=2)
    step = cs.trigger_step_counts(speed_mm_s, cam)
    e1 = int(30.0 / cam.mm_per_count)
    f1 = sim.frame(e1, 0, speed_mm_s=speed_mm_s, gain_db=gain_db)
    f2 = sim.frame(e1 + step, 1, speed_mm_s=speed_mm_s, gain_db=gain_db)
    return cam, f1.image, f2.image, step * cam.px_per_count, check


def _fast_setups(min_time: float) -> list[dict]:
    out = []
    for name, speed in FAST_SETUPS:
        setup = cset.NAMED_SETUPS[name]
        cam, img1, img2, shift, check = _fast_frames(setup, speed)
        rec = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm, radius_mm=60.0, cut_feed_mm_s=200.0,
                                           rpm=3000.0, pitch_mm=2.0), img1.shape)
        pairs = rate(lambda: rec.pair(img1, img2, shift, find_marks=False), min_time)
        pairs_marks = rate(lambda: rec.pair(img1, img2, shift), min_time)
        res = rec.pair(img1, img2, shift)
        out.append({"setup": name, "frame_px": [cam.width_px, cam.height_px], "speed_mm_s": speed,
                    "fps": setup.fps, "strobe_us": setup.strobe_us, "shift_px": round(shift, 3),
                    "blur_px": round(check.blur_px, 3), "marks_found": len(res.marks),
                    "pairs_needed_per_s": setup.fps,
                    "pairs_per_s": round(pairs, 1), "pairs_per_s_with_marks": round(pairs_marks, 1),
                    "x_real_time": round(pairs / setup.fps, 1),
                    "x_real_time_with_marks": round(pairs_marks / setup.fps, 1)})
    return out


def _frames():
    x, h = _surface()
    cam = cs.CameraConfig()
    scene = cs.make_scene(x, h, camera=cam, species="oak", exposure_s=EXPOSURE_S,
                          gain_db=GAIN_DB, seed=1)
    sim = cs.CameraSim(scene, cam, seed=2)
    step = cs.trigger_step_counts(SPEED_MM_S, cam)
    e1 = int(30.0 / cam.mm_per_count)
    f1 = sim.frame(e1, 0, speed_mm_s=SPEED_MM_S, exposure_s=EXPOSURE_S, gain_db=GAIN_DB)
    f2 = sim.frame(e1 + step, 1, speed_mm_s=SPEED_MM_S, exposure_s=EXPOSURE_S, gain_db=GAIN_DB)
    return cam, f1.image, f2.image, step * cam.px_per_count


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON result to this file")
    ap.add_argument("--quick", action="store_true", help="shorter timings (smoke run)")
    args = ap.parse_args(argv)
    min_time = 0.05 if args.quick else 0.5
    cv2.setNumThreads(1)

    t0 = time.perf_counter()
    cam, img1, img2, shift = _frames()
    sim_s = time.perf_counter() - t0
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, radius_mm=60.0, cut_feed_mm_s=200.0, rpm=3000.0,
                      pitch_mm=2.0)
    rec = ph.Reconstructor(cfg, img1.shape)
    full = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm, undistort_mode="remap"),
                            img1.shape)

    pairs = rate(lambda: rec.pair(img1, img2, shift, find_marks=False), min_time)
    pairs_marks = rate(lambda: rec.pair(img1, img2, shift), min_time)
    pairs_remap = rate(lambda: full.pair(img1, img2, shift, find_marks=False), min_time)
    undistort = rate(lambda: full.undistorted(img1), min_time)
    copy = rate(lambda: img1.copy(), min_time)
    res = rec.pair(img1, img2, shift)
    check = full.pair(img1, img2, shift, find_marks=False)
    fast = _fast_setups(min_time)
    result = {
        "case": {"frame_px": [cam.width_px, cam.height_px], "bits": cam.bits,
                 "species": "oak", "speed_mm_s": SPEED_MM_S, "exposure_s": EXPOSURE_S,
                 "shift_px": round(shift, 3), "undistort_mode": rec.mode,
                 "marks_found": len(res.marks), "height_units": res.height_units},
        "pairs_per_s": round(pairs, 1),
        "pairs_per_s_with_marks": round(pairs_marks, 1),
        "pairs_per_s_full_remap": round(pairs_remap, 1),
        "x_real_time": round(pairs / CAMERA_FPS, 1),
        "x_real_time_with_marks": round(pairs_marks / CAMERA_FPS, 1),
        "aim_x_real_time": AIM_X_REAL_TIME,
        "meets_aim": bool(pairs_marks / CAMERA_FPS >= AIM_X_REAL_TIME),
        "baseline": {
            "undistort_frames_per_s": round(undistort, 1),
            "copy_frames_per_s": round(copy, 1),
            "pair_vs_one_undistort": round(pairs / undistort, 2),
            "pair_vs_one_copy": round(pairs / copy, 4),
            "fast_path_speedup_vs_full_remap": round(pairs / pairs_remap, 2),
        },
        "fast_vs_full_remap_profile_corr": round(pse.correlation(res.height_ps_um,
                                                                check.height_ps_um), 6),
        "fast_setups": fast,
        "simulation_s": round(sim_s, 2),
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "opencv": cv2.__version__, "cpu": platform.processor() or platform.machine(),
                    "threads": 1},
    }
    emit(result, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
