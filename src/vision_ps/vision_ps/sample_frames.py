"""Write simulated photometric frames of a planed workpiece, to try planer-ps or dps_camera's folder source.

A surface cut by the surface simulator (ECAT, chapter 3), imaged by the camera simulation (section 4.6:
Appendix A camera, lights at zenith 80 deg and azimuths 0, 180, 150 deg) as the workpiece moves at
``--speed-mm-s``; one frame per hardware trigger, lights alternating.  Writes ``frame0.png`` ...,
``encoders.csv`` (``file,encoder_count,light_index``: the folder source's format) and
``truth.csv`` (``x_mm,height_um`` of the cut surface), then prints the ``planer-ps`` command line
that reconstructs the first pair and the ``dps_camera`` parameters that play the folder.

Command: ``python -m vision_ps.sample_frames OUT_DIR [--species oak] [--frames 3] [--speed-mm-s 50]
[--rows 256] [--pitch-mm 2.0] [--radius-mm 60] [--seed 1]``.
"""
from __future__ import annotations

import os
import pathlib
import sys

import cv2
import numpy as np

from planer_tools.cli import OneLineArgumentParser

from . import camera_sim as cs
from .albedo import SPECIES

RPM = 3000.0


def write_frames(out: pathlib.Path, species: str = "oak", frames: int = 3, speed_mm_s: float = 50.0,
                 rows: int = 256, pitch_mm: float = 2.0, radius_mm: float = 60.0, seed: int = 1) -> str:
    """Write the frames and CSVs into ``out``; return the matching planer-ps command line."""
    from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
    feed = pitch_mm * RPM / 60.0            # one knife: pitch = v / n (eq. 3.1)
    length_mm = 150.0
    surface = simulate_surface(CuttingParams((radius_mm,), feed, RPM), revs=int(length_mm / pitch_mm))
    x, h = resample_uniform(surface, 0.005)
    cam = cs.CameraConfig(height_px=rows)
    sim = cs.CameraSim(cs.make_scene(x, h, camera=cam, species=species, seed=seed), cam, seed=seed + 1)
    step = cs.trigger_step_counts(speed_mm_s, cam)
    blur_mm = speed_mm_s * 1e-3
    table0_mm = x[0] + 5.0 - sim.view_range_mm(0.0, blur_mm)[0]       # first view 5 mm inside the cut
    first = int(np.ceil(table0_mm / cam.mm_per_count))
    last_hi = sim.view_range_mm((first + (frames - 1) * step) * cam.mm_per_count + 1.0, blur_mm)[1]
    if last_hi > x[-1]:
        raise cs.CameraSimError(f"{frames} frames at {speed_mm_s:g} mm/s need {last_hi - x[0]:.0f} mm of "
                                f"workpiece; expected fewer frames or a lower speed (150 mm simulated)")
    out.mkdir(parents=True, exist_ok=True)
    rows_csv = ["file,encoder_count,light_index"]
    for k in range(frames):
        f = sim.frame(first + k * step, k % 3, speed_mm_s=speed_mm_s)
        name = f"frame{k}.png"
        if not cv2.imwrite(str(out / name), f.image):
            raise OSError(f"cannot write {out / name}")
        rows_csv.append(f"{name},{f.encoder_count},{f.light_index}")
    (out / "encoders.csv").write_text("\n".join(rows_csv) + "\n")
    (out / "truth.csv").write_text("x_mm,height_um\n" + "\n".join(f"{a:.4f},{b:.5f}" for a, b in zip(x, h)) + "\n")
    third = f" --image3 {out / 'frame2.png'}" if frames >= 3 else ""
    return (f"planer-ps --image1 {out / 'frame0.png'} --image2 {out / 'frame1.png'}{third} "
            f"--px-per-mm {cam.px_per_mm:.6g} --shift-counts {step} --px-per-count {cam.px_per_count:g} "
            f"--radius-mm {radius_mm:g} --cut-feed-mm-s {feed:g} --rpm {RPM:g} --json")


def _out_dir_problem(out: str) -> str | None:
    """Why OUT_DIR cannot be made or written (checked before the simulation), or None."""
    there = pathlib.Path(out).absolute()
    while not there.exists():
        there = there.parent
    if not there.is_dir():
        return f"OUT_DIR {out}: {there} is a file; expected a directory (created if missing)"
    if not os.access(there, os.W_OK):
        return f"OUT_DIR {out}: directory {there} is not writable"
    return None


def main(argv=None) -> int:
    p = OneLineArgumentParser(prog="python -m vision_ps.sample_frames", description=__doc__.split("\n")[0])
    p.add_argument("out", metavar="OUT_DIR", help="directory to write the frames into (created)")
    p.add_argument("--species", default="oak", choices=sorted(SPECIES), help="albedo field (Table 4.1)")
    p.add_argument("--frames", type=int, default=3, help="how many frames (lights 0, 1, 2, 0, ...; >= 2)")
    p.add_argument("--speed-mm-s", type=float, default=50.0, help="workpiece speed under the camera")
    p.add_argument("--rows", type=int, default=256, help="sensor rows (1..964; 1292 columns always)")
    p.add_argument("--pitch-mm", type=float, default=2.0, help="cuttermark pitch of the one-knife surface")
    p.add_argument("--radius-mm", type=float, default=60.0, help="knife radius")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    problems = [(args.frames >= 2, f"--frames {args.frames}: expected >= 2"),
                (1 <= args.rows <= 964, f"--rows {args.rows}: expected 1..964"),
                (0 < args.speed_mm_s <= 1670, f"--speed-mm-s {args.speed_mm_s:g}: expected 0 < v <= 1670"),
                (0.2 <= args.pitch_mm <= 10, f"--pitch-mm {args.pitch_mm:g}: expected 0.2..10 mm"),
                (20 <= args.radius_mm <= 200, f"--radius-mm {args.radius_mm:g}: expected 20..200 mm"),
                (not (problem := _out_dir_problem(args.out)), problem)]
    for ok, message in problems:
        if not ok:                       # also false for NaN
            print(f"sample_frames: {message}", file=sys.stderr)
            return 2
    try:
        command = write_frames(pathlib.Path(args.out), args.species, args.frames, args.speed_mm_s, args.rows,
                               args.pitch_mm, args.radius_mm, args.seed)
    except (OSError, cs.CameraSimError) as exc:
        print(f"sample_frames: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.frames} frames, encoders.csv and truth.csv to {args.out}")
    print(command)
    print(f"dps_camera --ros-args -p source:=folder -p folder:={args.out} -p height_px:={args.rows}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
