#!/usr/bin/env python3
"""Benchmark of the ECAT surface simulator: speed at 0.01 um accuracy, and against a baseline.

Case: Table 5.1 (4 knives, 75 mm, 3000 rpm, 600 mm/s) with section 5.2's 3 um once-per-revolution
vibration, 5 revolutions, ECAT.  The simulator solves cusps and lowest points exactly, so its
mark widths and heights do not depend on sampling; what sampling controls is the profile
polyline (``points_per_path`` samples on each knife path between its two cusps).  The accuracy
curve gives the polyline's worst height error against the exact surface (the knife paths
evaluated at every point of a 0.5 um grid).  The baseline is the naive procedure the thesis
describes: sample every path over its lower half-turn, take the lowest path on a grid of the
same spacing and cut the chords at each change of path (eq. 3.26).  Results are ratios
measured in the same run.  One core, no timing assertions anywhere.

Usage: python bench/bench_surface.py [--out FILE] [--quick]
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "plant_sim"))

from plant_sim.dense_reference import dense_marks, dense_surface, thesis_paths  # noqa: E402
from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface  # noqa: E402

from benchlib import emit, rate  # noqa: E402

TARGET_UM = 0.01
CASE = dict(knives=4, radius_mm=75.0, rpm=3000.0, feed_mm_s=600.0, vib_um=3.0, vib_per_rev=1.0,
            psi_rad=-math.pi / 2, revs=5, model="ecat",
            source="Table 5.1 with the 3 um once-per-revolution vibration of section 5.2 case 2")
PARAMS = CuttingParams((CASE["radius_mm"],) * CASE["knives"], CASE["feed_mm_s"], CASE["rpm"],
                       CASE["vib_um"], CASE["vib_per_rev"], CASE["psi_rad"])
CHECK_SPACING_MM = 0.0005




def _simulate(points=None, tolerance=TARGET_UM):
    return simulate_surface(PARAMS, model=CASE["model"], revs=CASE["revs"], points_per_mark=points,
                            profile_tolerance_um=tolerance, check=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON result to this file")
    ap.add_argument("--quick", action="store_true", help="shorter timings (smoke run)")
    args = ap.parse_args(argv)
    min_time = 0.05 if args.quick else 0.4

    exact = _simulate(points=5)
    grid = np.arange(exact.x_mm[0], exact.x_mm[-1], CHECK_SPACING_MM)
    truth = exact.geometry.heights_um(grid)
    truth_marks = exact.marks

    def profile_error(surface) -> float:
        return float(np.abs(np.interp(grid, surface.x_mm, surface.height_um) - truth).max())

    curve = []
    for points in (3, 5, 9, 17, 33, 49, 65, 129, 257):
        surface = _simulate(points=points)
        curve.append({"points_per_path": points, "height_error_um": profile_error(surface),
                      "mark_height_error_um": float(np.abs(surface.marks.height_um
                                                           - truth_marks.height_um).max()),
                      "mark_width_error_mm": float(np.abs(surface.marks.width_mm
                                                          - truth_marks.width_mm).max()),
                      "profiles_per_s": rate(lambda p=points: _simulate(points=p), min_time)})
    reaching = next(row for row in curve if row["height_error_um"] <= TARGET_UM)

    auto = _simulate()
    auto_row = {"points_per_path": int((auto.x_mm.size - 1) / len(auto.marks)) + 1,
                "height_error_um": profile_error(auto),
                "profiles_per_s": rate(_simulate, min_time)}
    uniform_rate = rate(lambda: resample_uniform(_simulate(), 0.01), min_time)

    # Baseline: dense sampling over the lower half-turn and a point-wise minimum.
    def baseline(points):
        x, y = thesis_paths(PARAMS.radii_mm, PARAMS.feed_mm_s, PARAMS.rpm, CASE["revs"],
                            PARAMS.vib_um, PARAMS.vib_per_rev, PARAMS.psi_rad, CASE["model"],
                            points=points)
        spacing = math.pi * CASE["radius_mm"] / (points - 1)  # sample spacing at the bottom
        return dense_surface(x, y, spacing)

    base_curve = []
    for points in (1_001, 2_001, 4_001, 6_001, 10_001, 20_001, 60_001):
        dense = baseline(points)
        px, ph = dense.profile()
        inside = (grid > px[0]) & (grid < px[-1])
        approx = np.interp(grid[inside], px, ph)
        offset = approx - truth[inside]
        rows = [r for r in dense_marks(dense) if exact.x_mm[0] - 1e-3 < r[1] < exact.x_mm[-1]]
        heights = np.array([r[5] for r in rows])
        n = min(heights.size, truth_marks.height_um.size)
        base_curve.append({
            "points_per_path": points,
            "height_error_um": float(np.abs(offset - np.median(offset)).max()),
            "mark_height_error_um": float(np.abs(heights[:n] - truth_marks.height_um[:n]).max())
            if n == truth_marks.height_um.size else None,
            "profiles_per_s": rate(lambda p=points: baseline(p), min_time / 4),
        })
    base_reaching = next((row for row in base_curve
                          if row["height_error_um"] <= TARGET_UM
                          and row["mark_height_error_um"] is not None
                          and row["mark_height_error_um"] <= TARGET_UM), base_curve[-1])

    result = {"surface": {
        "case": CASE,
        "target_height_error_um": TARGET_UM,
        "profiles_per_s": reaching["profiles_per_s"],
        "points_per_path": reaching["points_per_path"],
        "height_error_um": reaching["height_error_um"],
        "mark_height_error_um": reaching["mark_height_error_um"],
        "mark_width_error_mm": reaching["mark_width_error_mm"],
        "sampling": "points on each knife path between its two cusps (cusps and lowest point "
                    "exact); height_error_um = worst profile-polyline error vs the exact surface",
        "accuracy_curve": curve,
        "default_tolerance_0p01um": auto_row,
        "uniform_0p01mm_exact_profiles_per_s": uniform_rate,
        "reference": f"knife paths evaluated exactly on a {CHECK_SPACING_MM * 1e3:g} um grid; "
                     f"the finest baseline ({base_curve[-1]['points_per_path']} points/path) "
                     f"agrees within {base_curve[-1]['height_error_um']:.1e} um",
        "baseline": {
            "method": "dense sampling of each lower half-turn, point-wise minimum on a grid of "
                      "the bottom sample spacing, chord intersection at path changes (eq. 3.26)",
            "points_per_path": base_reaching["points_per_path"],
            "height_error_um": base_reaching["height_error_um"],
            "mark_height_error_um": base_reaching["mark_height_error_um"],
            "profiles_per_s": base_reaching["profiles_per_s"],
            "accuracy_curve": base_curve,
        },
        "speedup_vs_baseline_at_target": reaching["profiles_per_s"] / base_reaching["profiles_per_s"],
        "host": {"python": platform.python_version(), "numpy": np.__version__,
                 "machine": platform.machine(), "cpus": os.cpu_count(), "cores_used": 1},
    }}
    emit(result, args.out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
