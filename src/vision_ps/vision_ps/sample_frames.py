"""Write simulated photometric frames of a planed workpiece, to try planer-ps or dps_camera's folder source.

A surface cut by the surface simulator (ECAT, chapter 3), imaged by the camera simulation (section 4.6:
Appendix A camera, lights at zenith 80 deg and azimuths 0, 180, 150 deg) as the workpiece moves at
``--speed-mm-s``; one frame per hardware trigger, lights alternating.  The camera set-up (``--fps``,
``--exposure-us``, ``--strobe-us`` with ``--strobe-overdrive``, ``--rows`` read out) is checked first
(``camera_setup.check_setup``: frame spacing, pair overlap, blur, the sensor's frame rate at that many
rows) and refused with the numbers, and what would work, when no pair could be reconstructed.  The gain
restores the light of the 1 ms default unless ``--gain-db`` is given (at most 24.4 dB, Appendix E).  The
workpiece is as long as the frames need (at least 150 mm).

Writes ``frame0.png`` ..., ``encoders.csv`` (``file,encoder_count,light_index``: the folder source's
format), ``truth.csv`` (``x_mm,height_um`` of the cut surface) and ``setup.json`` (the set-up and where
frame 0 really looked), then prints the ``planer-ps`` command line that reconstructs the first pair (its
profile to ``profile.csv``), the ``dps_camera`` parameters that play the folder and the set-up check.
``--compare`` compares that ``profile.csv`` with the truth: profile correlation (eq. 4.13, both detrended)
and the largest mark-width error (from planer-ps's JSON on stdin, optional); with ``--knives`` > 1 also the
trough heights and the per-knife run-out estimate (``near_light_study.score``).

Real lights: ``--light-distance-mm D`` puts the lights D from the field centre (point lights, LEDs with a cos^m
fall-off, ``--falloff``) and writes ``flat1.npz``, ``flat2.npz`` (and ``flat3.npz``): the flats of a white target
under each light, mean of ``--flat-frames`` frames (``flat_sim``); the printed planer-ps line then passes the
light positions and the flats.  ``--knives 4`` cuts with four knives whose run-outs are drawn from ``--seed``
(sd 3 um), as the near-light study's surfaces.

Command: ``python -m vision_ps.sample_frames OUT_DIR [--species oak] [--frames 3] [--speed-mm-s 50]
[--fps 30] [--exposure-us 1000] [--strobe-us 0] [--strobe-overdrive 1] [--gain-db G] [--rows 256]
[--pitch-mm 2.0] [--radius-mm 60] [--knives 1] [--light-distance-mm D [--falloff 1] [--flat-frames 16]]
[--seed 1] [--compare]``.
"""
from __future__ import annotations

import json
import math
import pathlib
import sys

import cv2
import numpy as np

from planer_tools.cli import OneLineArgumentParser, output_dir_problem

from . import camera_setup as setup_mod
from . import camera_sim as cs
from .albedo import SPECIES

RPM = 3000.0
MIN_LENGTH_MM = 150.0
MAX_SPEED_MM_S = 5000.0
PROFILE_CSV = "profile.csv"
TRUTH_MARKS_CSV = "truth_marks.csv"
SETUP_JSON = "setup.json"


def camera_for(setup: setup_mod.CameraSetup) -> cs.CameraConfig:
    """The simulated camera of a set-up."""
    return cs.CameraConfig(width_px=setup.width_px, height_px=setup.rows, fov_mm=setup.fov_mm, fps=setup.fps,
                           exposure_us=setup.exposure_us, strobe_us=setup.strobe_us,
                           strobe_overdrive=setup.strobe_overdrive).validate()


def write_frames(out: pathlib.Path, species: str = "oak", frames: int = 3, speed_mm_s: float = 50.0,
                 rows: int = 256, pitch_mm: float = 2.0, radius_mm: float = 60.0, seed: int = 1, *,
                 fps: float = 30.0, exposure_us: float = 1000.0, strobe_us: float = 0.0,
                 strobe_overdrive: float = 1.0, gain_db: float | None = None, knives: int = 1,
                 light_distance_mm: float | None = None, falloff: float = 1.0,
                 flat_frames: int = 16) -> tuple[str, setup_mod.SetupCheck]:
    """Write the frames, CSVs and setup.json into ``out``; return the planer-ps command line and the set-up
    check.  Raises ``camera_setup.SetupError`` for a set-up that cannot work at ``speed_mm_s``."""
    from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
    from .flat_field import save_flat
    from .flat_sim import simulated_flats
    from .near_light import format_positions, positions_at_distance
    setup = setup_mod.CameraSetup(fps=fps, exposure_us=exposure_us, rows=rows, strobe_us=strobe_us,
                                  strobe_overdrive=strobe_overdrive, lights=min(frames, 3))
    check = setup_mod.check_setup(speed_mm_s, setup, pitch_mm).raise_if_unworkable()
    if gain_db is None:
        gain_db = min(check.gain_db_needed, setup_mod.MAX_GAIN_DB)
    cam = camera_for(setup)
    step = cs.trigger_step_counts(speed_mm_s, cam)
    feed = pitch_mm * knives * RPM / 60.0   # pitch = v / (z n) (eq. 3.1)
    # first view 5 mm inside the cut, the frames' travel, the field (+10 % for distortion) and a margin
    length_mm = max(MIN_LENGTH_MM, 5.0 + (frames - 1) * step * cam.mm_per_count + 1.1 * cam.fov_mm + 20.0)
    runouts_um = np.zeros(knives)
    if knives > 1:
        runouts_um = np.random.default_rng([seed, 31]).normal(0.0, 3.0, knives)
        runouts_um -= runouts_um[0]
    surface = simulate_surface(CuttingParams(tuple(radius_mm + r * 1e-3 for r in runouts_um), feed, RPM),
                               revs=int(math.ceil(length_mm / (pitch_mm * knives))))
    x, h = resample_uniform(surface, 0.005)
    az = cs.AZIMUTHS_DEG
    positions = None if light_distance_mm is None else positions_at_distance(light_distance_mm, cs.ZENITH_DEG, az)
    lights = cs.LightConfig(positions_mm=positions, falloff_exponent=falloff)
    scene = cs.make_scene(x, h, camera=cam, species=species, lights=lights, exposure_s=exposure_us * 1e-6,
                          gain_db=gain_db, seed=seed)
    sim = cs.CameraSim(scene, cam, lights, seed=seed + 1)
    blur_mm = check.blur_mm
    table0_mm = x[0] + 5.0 - sim.view_range_mm(0.0, blur_mm)[0]       # first view 5 mm inside the cut
    first = int(np.ceil(table0_mm / cam.mm_per_count))
    last_hi = sim.view_range_mm((first + (frames - 1) * step) * cam.mm_per_count + 1.0, blur_mm)[1]
    if last_hi > x[-1]:
        raise cs.CameraSimError(f"{frames} frames at {speed_mm_s:g} mm/s need {last_hi - x[0]:.0f} mm of "
                                f"workpiece; {x[-1] - x[0]:.0f} mm simulated")
    out.mkdir(parents=True, exist_ok=True)
    rows_csv = ["file,encoder_count,light_index"]
    shots = []
    for k in range(frames):
        f = sim.frame(first + k * step, k % 3, speed_mm_s=speed_mm_s, gain_db=gain_db)
        name = f"frame{k}.png"
        if not cv2.imwrite(str(out / name), f.image):
            raise OSError(f"cannot write {out / name}")
        rows_csv.append(f"{name},{f.encoder_count},{f.light_index}")
        shots.append({"file": name, "encoder_count": f.encoder_count, "light_index": f.light_index,
                      "table_mm": f.table_mm, "exposure_s": f.exposure_s})
    (out / "encoders.csv").write_text("\n".join(rows_csv) + "\n")
    (out / "truth.csv").write_text("x_mm,height_um\n" + "\n".join(f"{a:.4f},{b:.5f}" for a, b in zip(x, h)) + "\n")
    t = surface.marks
    own = ~(np.isclose(t.x_mm, t.left_mm, atol=1e-9) | np.isclose(t.x_mm, t.right_mm, atol=1e-9))
    (out / TRUTH_MARKS_CSV).write_text("x_mm,knife\n" + "\n".join(
        f"{a:.5f},{int(k) + 1}" for a, k in zip(t.x_mm[own], t.knife[own])) + "\n")   # the thesis's 1-based knives
    flags = ""
    if positions is not None:
        flags = f" --light-positions-mm '{format_positions(positions)}'"
        if flat_frames:
            flats = simulated_flats(cam, lights, exposure_s=exposure_us * 1e-6, gain_db=gain_db, camera_seed=seed + 1,
                                    frames=flat_frames, noise_seed=seed, light_indices=range(min(frames, 3)))
            for k, flat in enumerate(flats):
                save_flat(str(out / f"flat{k + 1}.npz"), flat)
            flags += (f" --flat1 {out / 'flat1.npz'} --flat2 {out / 'flat2.npz'} --exposure-us "
                      f"{flats[0].exposure_s * 1e6:g} --gain-db {gain_db:g}")
    meta = {"speed_mm_s": speed_mm_s, "fps": fps, "exposure_us": exposure_us, "strobe_us": strobe_us,
            "strobe_overdrive": strobe_overdrive, "rows": rows, "gain_db": gain_db, "pitch_mm": pitch_mm,
            "radius_mm": radius_mm, "px_per_mm": cam.px_per_mm, "mm_per_count": cam.mm_per_count,
            "trigger_step_counts": step, "view_offset_mm": sim.view_offset_mm,
            "principal_x_px": cam.principal[0], "frames": shots, "knives": knives,
            "runouts_um": [round(float(r), 4) for r in runouts_um], "light_positions_mm": format_positions(positions),
            "falloff_exponent": falloff if positions is not None else None,
            "flat_frames": flat_frames if positions is not None else 0}
    (out / SETUP_JSON).write_text(json.dumps(meta, indent=1) + "\n")
    # the third frame (albedo spread, section 4.5) only when it still overlaps frame 0 (shift 2 D)
    fits3 = 2 * step * cam.px_per_count <= cam.width_px - setup_mod.MIN_COMMON_PX
    third = f" --image3 {out / 'frame2.png'}" if frames >= 3 and fits3 else ""
    command = (f"planer-ps --image1 {out / 'frame0.png'} --image2 {out / 'frame1.png'}{third} "
               f"--px-per-mm {cam.px_per_mm:.6g} --shift-counts {step} --px-per-count {cam.px_per_count:g} "
               f"--radius-mm {radius_mm:g} --cut-feed-mm-s {feed:g} --rpm {RPM:g}{flags} --csv {out / PROFILE_CSV} "
               "--json")
    return command, check


def compare_with_truth(out: pathlib.Path, ps_json: dict | None = None) -> dict:
    """Profile correlation (eq. 4.13, both detrended) of ``profile.csv`` against ``truth.csv`` where frame 0
    looked, and, with planer-ps's JSON, the mark widths against the pitch.  Raises ValueError."""
    from .integration import detrend
    from .ps_equations import correlation
    try:
        meta = json.loads((out / SETUP_JSON).read_text())
        truth = np.loadtxt(out / "truth.csv", delimiter=",", skiprows=1, ndmin=2)
        prof = np.loadtxt(out / PROFILE_CSV, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"--compare {out}: cannot read {SETUP_JSON}, truth.csv or {PROFILE_CSV} ({exc}); expected "
                         "the files this command and the planer-ps line it prints write") from None
    f0 = meta["frames"][0]
    # image x (mm from column 0) -> workpiece x: table - view offset - (x - cx / S_R) (registration)
    xw = f0["table_mm"] - meta["view_offset_mm"] - (prof[:, 0] - meta["principal_x_px"] / meta["px_per_mm"])
    true_h = np.interp(xw, truth[:, 0], truth[:, 1])
    result = {"profile_corr": round(correlation(detrend(prof[:, 1]), detrend(true_h)), 5), "samples": len(prof)}
    if meta.get("knives", 1) > 1 and (out / TRUTH_MARKS_CSV).exists():
        from .near_light_study import score
        marks = np.loadtxt(out / TRUTH_MARKS_CSV, delimiter=",", skiprows=1, ndmin=2)
        order = np.argsort(xw)
        sc = score(xw[order], prof[order, 1], true_h[order], marks[:, 0], marks[:, 1].astype(int))
        result.update({k: round(sc[k], 5) for k in ("corr_highpass", "trough_rms_um", "runout_worst_um")})
    if ps_json is not None:
        widths = np.array([m["width_mm"] for m in ps_json.get("marks", [])])
        result["marks"] = int(widths.size)
        result["width_error_max_mm"] = round(float(np.max(np.abs(widths - meta["pitch_mm"]))), 5) if widths.size \
            else None
    return result


def _out_dir_problem(out: str) -> str | None:
    """Why OUT_DIR cannot be made or written (checked before the simulation), or None."""
    return output_dir_problem("OUT_DIR", out)


def _compare(out: str) -> int:
    text = "" if sys.stdin is None or sys.stdin.isatty() else sys.stdin.read()
    try:
        ps_json = json.loads(text) if text.strip() else None
    except json.JSONDecodeError:
        print("sample_frames: --compare: stdin is not planer-ps's JSON; expected `planer-ps ... --json | "
              "python -m vision_ps.sample_frames OUT_DIR --compare` or no stdin", file=sys.stderr)
        return 2
    try:
        print(json.dumps(compare_with_truth(pathlib.Path(out), ps_json)))
    except ValueError as exc:
        print(f"sample_frames: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    p = OneLineArgumentParser(prog="python -m vision_ps.sample_frames", description=__doc__.split("\n")[0])
    p.add_argument("out", metavar="OUT_DIR", help="directory to write the frames into (created)")
    p.add_argument("--species", default="oak", choices=sorted(SPECIES), help="albedo field (Table 4.1)")
    p.add_argument("--frames", type=int, default=3, help="how many frames (lights 0, 1, 2, 0, ...; >= 2)")
    p.add_argument("--speed-mm-s", type=float, default=50.0, help="workpiece speed under the camera")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate (at most the sensor's at --rows)")
    p.add_argument("--exposure-us", type=float, default=1000.0, help="exposure (shutter open), >= 35 us")
    p.add_argument("--strobe-us", type=float, default=0.0, help="light pulse inside the exposure (0: no strobe)")
    p.add_argument("--strobe-overdrive", type=float, default=1.0, help="strobe peak light over the continuous light")
    p.add_argument("--gain-db", type=float, help="camera gain 0..24.4 dB (default: restores the 1 ms light level)")
    p.add_argument("--rows", type=int, default=256, help="sensor rows read out (1..964; 1292 columns always)")
    p.add_argument("--pitch-mm", type=float, default=2.0, help="cuttermark pitch of the one-knife surface")
    p.add_argument("--radius-mm", type=float, default=60.0, help="knife radius")
    p.add_argument("--knives", type=int, default=1, help="knives (> 1: run-outs drawn from --seed, sd 3 um)")
    p.add_argument("--light-distance-mm", type=float, help="point lights this far from the field centre (default: "
                                                            "collimated); writes flats")
    p.add_argument("--falloff", type=float, default=1.0, help="with --light-distance-mm: LED fall-off m of cos^m")
    p.add_argument("--flat-frames", type=int, default=16, help="with --light-distance-mm: target frames per flat "
                                                                "(0: no flats)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--compare", action="store_true", help="compare OUT_DIR/profile.csv (and planer-ps JSON on "
                                                          "stdin) with the truth instead of writing frames")
    args = p.parse_args(argv)
    if args.compare:
        return _compare(args.out)
    problems = [(args.frames >= 2, f"--frames {args.frames}: expected >= 2"),
                (1 <= args.rows <= 964, f"--rows {args.rows}: expected 1..964"),
                (0 < args.speed_mm_s <= MAX_SPEED_MM_S,
                 f"--speed-mm-s {args.speed_mm_s:g}: expected 0 < v <= {MAX_SPEED_MM_S:g}"),
                (0 < args.fps <= 100000, f"--fps {args.fps:g}: expected 0 < fps <= 100000"),
                (0 < args.exposure_us <= 1e6, f"--exposure-us {args.exposure_us:g}: expected 0 < t <= 1e6"),
                (0 <= args.strobe_us <= 1e6, f"--strobe-us {args.strobe_us:g}: expected 0 (none) .. 1e6"),
                (1 <= args.strobe_overdrive <= 100, f"--strobe-overdrive {args.strobe_overdrive:g}: expected 1..100"),
                (args.gain_db is None or 0 <= args.gain_db <= setup_mod.MAX_GAIN_DB,
                 f"--gain-db {args.gain_db}: expected 0..{setup_mod.MAX_GAIN_DB:g} dB (Appendix E)"),
                (0.2 <= args.pitch_mm <= 10, f"--pitch-mm {args.pitch_mm:g}: expected 0.2..10 mm"),
                (20 <= args.radius_mm <= 200, f"--radius-mm {args.radius_mm:g}: expected 20..200 mm"),
                (1 <= args.knives <= 8, f"--knives {args.knives}: expected 1..8"),
                (args.light_distance_mm is None or 100 <= args.light_distance_mm <= 1e5,
                 f"--light-distance-mm {args.light_distance_mm}: expected 100..100000 mm"),
                (0 <= args.falloff <= 50, f"--falloff {args.falloff:g}: expected 0..50"),
                (args.flat_frames == 0 or 2 <= args.flat_frames <= 1000,
                 f"--flat-frames {args.flat_frames}: expected 0 (none) or 2..1000"),
                (not (problem := _out_dir_problem(args.out)), problem)]
    for ok, message in problems:
        if not ok:                       # also false for NaN
            print(f"sample_frames: {message}", file=sys.stderr)
            return 2
    try:
        command, check = write_frames(pathlib.Path(args.out), args.species, args.frames, args.speed_mm_s, args.rows,
                                      args.pitch_mm, args.radius_mm, args.seed, fps=args.fps,
                                      exposure_us=args.exposure_us, strobe_us=args.strobe_us,
                                      strobe_overdrive=args.strobe_overdrive, gain_db=args.gain_db, knives=args.knives,
                                      light_distance_mm=args.light_distance_mm, falloff=args.falloff,
                                      flat_frames=args.flat_frames)
    except (OSError, ValueError) as exc:      # CameraSimError and SetupError are ValueErrors
        print(f"sample_frames: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.frames} frames, encoders.csv, truth.csv and {SETUP_JSON} to {args.out}")
    print(command)
    print(f"dps_camera --ros-args -p source:=folder -p folder:={args.out} -p height_px:={args.rows} "
          f"-p fps:={args.fps:g} -p exposure_s:={args.exposure_us * 1e-6:g} -p strobe_us:={args.strobe_us:g} "
          f"-p strobe_overdrive:={args.strobe_overdrive:g}")
    print(check.summary())
    print(f"compare with the truth: <the planer-ps line> | python -m vision_ps.sample_frames {args.out} --compare")
    return 0


if __name__ == "__main__":
    sys.exit(main())
