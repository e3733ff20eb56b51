"""Choose a camera: mark-width error and profile correlation against feed speed for named camera set-ups.

For each set-up of ``camera_setup.NAMED_SETUPS`` and each feed speed v the study asks first whether a pair
can be taken at all (``camera_setup.check_setup``: frame spacing l = v / f and shift D = S_R l of eq.
4.14-4.15, the common columns of a pair, motion blur v t against 10 % of the mark pitch, the sensor's frame
rate at the rows read out); a refused point keeps the check's reason and what would work.  Otherwise it
simulates two frames of a one-knife oak surface of 2 mm pitch (``sample_frames.write_frames``: ECAT surface,
chapter 3; camera, strobe, blur and trigger jitter, section 4.6), reconstructs them with the ``planer-ps``
command line that ``sample_frames`` prints (``ps_cli.main``: eq. 4.7 gradients, integration, marks with the
absolute scale from the knife radius, eq. 8.2) and compares the profile with the cut surface
(``sample_frames.compare_with_truth``): the profile correlation (eq. 4.13, both detrended) and the worst
mark's width error against the cut's pitch (one knife: every mark is one pitch wide).  A point "meets" the
aim when that error is <= 0.05 mm and the correlation >= 0.98.  Each point also says whether successive
pairs share enough columns to be stitched (two lights: W - 2 D >= 8 columns) or the workpiece is seen with
gaps, and each set-up its speed limits (pair overlap, blur, stitching) from the same formulas.

Each point is simulated with ``--seeds`` N seeds (default 3: noise, albedo field, trigger jitter differ); it
reports the worst width error and the lowest correlation of them, as a camera must meet the aim every time.

Command: ``python -m vision_ps.speed_study --out-png FILE [--json] [--speeds-mm-s 50,500,1000,1670,3300]
[--setups NAME,...] [--seeds 3] [--keep-frames DIR]`` (console script ``planer-ps-study``).  Progress on stderr.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import pathlib
import shlex
import sys
import tempfile
import time

from planer_tools.cli import OneLineArgumentParser, output_dir_problem, png_path_problem

from . import camera_setup as setup_mod
from . import sample_frames as sf

__all__ = ["study", "run_point", "setup_limits", "plot", "main", "DEFAULT_SPEEDS_MM_S", "WIDTH_ERROR_AIM_MM",
           "CORR_AIM"]

PROG = "python -m vision_ps.speed_study"
DEFAULT_SPEEDS_MM_S = (50.0, 500.0, 1000.0, 1670.0, 3300.0)
WIDTH_ERROR_AIM_MM = 0.05
CORR_AIM = 0.98
PITCH_MM = 2.0
RADIUS_MM = 60.0
SPECIES = "oak"
FRAMES = 2           # one pair, two lights alternating (successive pairs one frame apart)


def setup_limits(setup: setup_mod.CameraSetup, pitch_mm: float = PITCH_MM) -> dict:
    """Fastest feed (mm/s) at which ``setup`` still has a pair's common columns, blur within the limit, and
    successive pairs that stitch (two lights), from l = v / f, D = S_R l (eq. 4.14-4.15) and b = v t."""
    ppm, w = setup.px_per_mm, setup.width_px
    stride = 1 if setup.lights <= 2 else setup.lights
    return {"pair_overlap_mm_s": round(setup.fps * (w - setup_mod.MIN_COMMON_PX) / ppm, 1),
            "stitch_mm_s": round(setup.fps * (w - setup_mod.MIN_STITCH_PX) / ((stride + 1) * ppm), 1),
            "blur_mm_s": round(setup_mod.BLUR_LIMIT_PITCH * pitch_mm / (setup.light_us * 1e-6), 1)}


def _describe(name: str, s: setup_mod.CameraSetup) -> dict:
    check = setup_mod.check_setup(0.0, s)
    return {"fps": s.fps, "rows": s.rows, "exposure_us": s.exposure_us, "strobe_us": s.strobe_us,
            "strobe_overdrive": s.strobe_overdrive, "camera": s.timing.name,
            "max_fps_at_rows": round(s.timing.max_fps(s.rows), 2),
            "roi_across_feed_mm": round(s.rows / s.px_per_mm, 2),
            "gain_db_for_1ms_light": round(check.gain_db_needed, 2), "limits": setup_limits(s),
            "sample_frames_flags": _flags(s)}


def _flags(s: setup_mod.CameraSetup) -> str:
    return (f"--fps {s.fps:g} --exposure-us {s.exposure_us:g} --rows {s.rows}"
            + (f" --strobe-us {s.strobe_us:g} --strobe-overdrive {s.strobe_overdrive:g}" if s.strobe_us else ""))


def _measure(setup: setup_mod.CameraSetup, speed_mm_s: float, work_dir: pathlib.Path, seed: int) -> dict:
    """Frames of one seed -> the planer-ps line sample_frames prints -> compared with the truth."""
    try:
        command, _ = sf.write_frames(work_dir, SPECIES, FRAMES, speed_mm_s, setup.rows, PITCH_MM, RADIUS_MM, seed,
                                     fps=setup.fps, exposure_us=setup.exposure_us, strobe_us=setup.strobe_us,
                                     strobe_overdrive=setup.strobe_overdrive)
    except (OSError, ValueError) as exc:       # SetupError, CameraSimError
        return {"seed": seed, "failed": f"sample_frames: {exc}"}
    from .ps_cli import main as planer_ps
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = planer_ps(shlex.split(command)[1:])         # the printed planer-ps line, minus "planer-ps"
    if rc != 0:
        return {"seed": seed, "failed": err.getvalue().strip()}
    ps_json = json.loads(out.getvalue())
    cmp = sf.compare_with_truth(work_dir, ps_json)
    meta = json.loads((work_dir / sf.SETUP_JSON).read_text())
    return {"seed": seed, "width_error_max_mm": cmp["width_error_max_mm"], "profile_corr": cmp["profile_corr"],
            "mark_widths_mm": [round(m["width_mm"], 4) for m in ps_json["marks"]], "samples": cmp["samples"],
            "gain_db": round(meta["gain_db"], 2), "saturated_fraction": ps_json["saturated_fraction"]}


def run_point(name: str, setup: setup_mod.CameraSetup, speed_mm_s: float, work_dir: pathlib.Path,
              seeds=(1,)) -> dict:
    """One set-up at one feed speed: refused (with the check's reason), failed (planer-ps's refusal, for any
    seed) or measured against the truth: the worst width error and the lowest correlation over ``seeds``."""
    setup = dataclasses.replace(setup, lights=FRAMES)
    check = setup_mod.check_setup(speed_mm_s, setup, PITCH_MM)
    point = {"setup": name, "speed_mm_s": speed_mm_s, "spacing_mm": round(check.spacing_mm, 3),
             "shift_px": round(check.shift_px, 2), "common_px": check.common_px,
             "stitch_px": round(check.stitch_px, 1), "stitched": bool(check.stitch_px >= setup_mod.MIN_STITCH_PX),
             "blur_um": round(1e3 * check.blur_mm, 2), "blur_px": round(check.blur_px, 3),
             "sample_frames": f"python -m vision_ps.sample_frames DIR --frames {FRAMES} --speed-mm-s {speed_mm_s:g} "
                              f"{_flags(setup)} --pitch-mm {PITCH_MM:g} --seed {seeds[0]}"}
    if not check.ok:
        more = f"; try {'; '.join(check.suggestions)}" if check.suggestions else ""
        return {**point, "status": "refused", "reason": "; ".join(check.problems) + more}
    runs = [_measure(setup, speed_mm_s, work_dir / f"seed{k}", k) for k in seeds]
    failed = [r for r in runs if "failed" in r]
    if failed:
        return {**point, "status": "failed", "reason": f"seed {failed[0]['seed']}: {failed[0]['failed']}",
                "runs": runs}
    errs = [r["width_error_max_mm"] for r in runs]
    werr = None if any(e is None for e in errs) else max(errs)       # None: a run found no marks
    corr = min(r["profile_corr"] for r in runs)
    meets = werr is not None and werr <= WIDTH_ERROR_AIM_MM and corr >= CORR_AIM
    return {**point, "status": "measured", "width_error_max_mm": werr, "profile_corr": corr,
            "truth_pitch_mm": PITCH_MM, "meets_aim": bool(meets), "runs": runs}


def study(setups: dict[str, setup_mod.CameraSetup], speeds_mm_s, seeds=(1, 2, 3), keep_frames: str | None = None,
          progress: bool = True) -> dict:
    """Every set-up at every speed (``run_point``); the JSON document of the study."""
    from planer_tools.progress import phase
    started = time.monotonic()
    points = []
    with contextlib.ExitStack() as stack:
        root = pathlib.Path(keep_frames) if keep_frames else pathlib.Path(
            stack.enter_context(tempfile.TemporaryDirectory(prefix="speed_study_")))
        total = len(setups) * len(speeds_mm_s)
        with phase("speed study", total, progress, unit="points") as bar:
            for name, s in setups.items():
                for v in speeds_mm_s:
                    bar.postfix(f"{name} at {v:g} mm/s")
                    points.append(run_point(name, s, float(v), root / f"{name}_{v:g}mm_s", tuple(seeds)))
                    bar.update(1)
            counts = {k: sum(p["status"] == k for p in points) for k in ("measured", "refused", "failed")}
            bar.postfix(", ".join(f"{n} {k}" for k, n in counts.items()))
    best = {}
    for name in setups:
        ok = [p["speed_mm_s"] for p in points if p["setup"] == name and p.get("meets_aim")]
        best[name] = max(ok) if ok else None
    return {"aim": {"width_error_max_mm": WIDTH_ERROR_AIM_MM, "profile_corr_min": CORR_AIM},
            "surface": {"species": SPECIES, "pitch_mm": PITCH_MM, "knife_radius_mm": RADIUS_MM, "knives": 1},
            "seeds": list(seeds), "speeds_mm_s": [float(v) for v in speeds_mm_s],
            "setups": {n: _describe(n, s) for n, s in setups.items()},
            "fastest_meeting_aim_mm_s": best, "points": points,
            "elapsed_s": round(time.monotonic() - started, 1)}


def plot(doc: dict, path: str) -> None:
    """Width error and correlation against feed speed, one line per set-up; refused points as x on the
    axis, planer-ps refusals as squares, hollow markers where successive pairs leave gaps."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.transforms import blended_transform_factory
    fig, axes = plt.subplots(2, 1, figsize=(9.5, 7.0), sharex=True)
    keys = (("width_error_max_mm", "worst mark-width error [mm]", WIDTH_ERROR_AIM_MM),
            ("profile_corr", "profile correlation with the cut", CORR_AIM))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(doc["setups"]):
        c = colours[i % len(colours)]
        pts = [p for p in doc["points"] if p["setup"] == name]
        for ax, (key, _, _) in zip(axes, keys):
            mp = [p for p in pts if p["status"] == "measured" and p[key] is not None]
            ax.plot([p["speed_mm_s"] for p in mp], [p[key] for p in mp], "-", color=c, lw=1.2,
                    label=name if key == keys[0][0] else None)
            for p in mp:
                ax.plot(p["speed_mm_s"], p[key], "o", ms=6, color=c, mfc=c if p["stitched"] else "white")
            axis = blended_transform_factory(ax.transData, ax.transAxes)
            for p in pts:
                if p["status"] != "measured":
                    ax.plot(p["speed_mm_s"], 0.03 + 0.04 * i, "x" if p["status"] == "refused" else "s",
                            ms=7, mew=2, color=c, transform=axis, clip_on=False)
    for ax, (_, label, aim) in zip(axes, keys):
        ax.axhline(aim, color="0.4", ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.set_xscale("log")
        ax.grid(alpha=0.3, which="both")
    measured = [p for p in doc["points"] if p["status"] == "measured"]
    axes[0].set_ylim(0.0, max([WIDTH_ERROR_AIM_MM] + [p["width_error_max_mm"] or 0.0 for p in measured]) * 1.15)
    axes[1].set_ylim(min([CORR_AIM] + [p["profile_corr"] for p in measured]) - 0.01, 1.001)
    axes[1].set_xticks(doc["speeds_mm_s"], [f"{v:g}" for v in doc["speeds_mm_s"]])
    axes[1].minorticks_off()
    axes[1].set_xlabel("feed speed [mm/s]")
    axes[0].set_title("Choosing a camera: o measured (hollow: gaps between pairs), x refused by the set-up "
                      "check,\nsquare: planer-ps refused; dashed: the aim", fontsize=10)
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise ValueError(f"--out-png {path}: cannot write ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)


def _text(doc: dict) -> str:
    lines = [f"{'set-up':16s} {'mm/s':>6s}  {'width err mm':>12s} {'corr':>7s}  result"]
    for p in doc["points"]:
        if p["status"] == "measured":
            w = "-" if p["width_error_max_mm"] is None else f"{p['width_error_max_mm']:.4f}"
            tail = ("meets the aim" if p["meets_aim"] else "misses the aim") + \
                ("" if p["stitched"] else f", gaps between pairs ({-p['stitch_px']:.0f} columns unseen)")
            lines.append(f"{p['setup']:16s} {p['speed_mm_s']:6g}  {w:>12s} {p['profile_corr']:7.4f}  {tail}")
        else:
            lines.append(f"{p['setup']:16s} {p['speed_mm_s']:6g}  {'-':>12s} {'-':>7s}  {p['status']}: {p['reason']}")
    for name, v in doc["fastest_meeting_aim_mm_s"].items():
        s = doc["setups"][name]
        lim = s["limits"]
        lines.append(f"{name}: sample_frames {s['sample_frames_flags']}; fastest meeting the aim "
                     f"{'none' if v is None else f'{v:g} mm/s'}; limits: pair overlap {lim['pair_overlap_mm_s']:g}, "
                     f"stitching {lim['stitch_mm_s']:g}, blur {lim['blur_mm_s']:g} mm/s")
    return "\n".join(lines)


def _parse_speeds(text: str) -> list[float]:
    try:
        vals = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ValueError(f"--speeds-mm-s {text!r}: expected comma-separated numbers") from None
    bad = [v for v in vals if not (0 < v <= sf.MAX_SPEED_MM_S)]      # also NaN
    if not vals or bad:
        raise ValueError(f"--speeds-mm-s {text!r}: expected speeds 0 < v <= {sf.MAX_SPEED_MM_S:g} mm/s")
    return sorted(set(vals))


def _parse_setups(text: str | None) -> dict[str, setup_mod.CameraSetup]:
    table = setup_mod.NAMED_SETUPS
    if text is None:
        return dict(table)
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in table]
    if not names or unknown:
        raise ValueError(f"--setups {text!r}: unknown {', '.join(unknown) or '(none given)'}; expected names from "
                         f"{', '.join(table)}")
    return {n: table[n] for n in dict.fromkeys(names)}


def _dir_problem(path: str) -> str | None:
    return output_dir_problem("--keep-frames", path)


def main(argv=None) -> int:
    p = OneLineArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    p.add_argument("--out-png", required=True, help="plot of width error and correlation against speed")
    p.add_argument("--json", action="store_true", help="print the whole study as one JSON object")
    p.add_argument("--speeds-mm-s", default=",".join(f"{v:g}" for v in DEFAULT_SPEEDS_MM_S),
                   help="feed speeds, comma-separated")
    p.add_argument("--setups", help=f"set-ups, comma-separated (default all: {', '.join(setup_mod.NAMED_SETUPS)})")
    p.add_argument("--seeds", type=int, default=3, help="simulations per point (seeds 1..N); the worst is plotted")
    p.add_argument("--keep-frames", help="write each point's frames, truth and profile under this directory")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = p.parse_args(argv)
    try:
        if not 1 <= args.seeds <= 20:
            raise ValueError(f"--seeds {args.seeds}: expected 1..20 simulations per point")
        speeds = _parse_speeds(args.speeds_mm_s)
        setups = _parse_setups(args.setups)
        for problem in (png_path_problem("--out-png", args.out_png),
                        _dir_problem(args.keep_frames) if args.keep_frames else None):
            if problem:
                raise ValueError(problem)
        doc = study(setups, speeds, range(1, args.seeds + 1), args.keep_frames, progress=not args.quiet)
        plot(doc, args.out_png)
    except (ValueError, OSError) as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(doc) if args.json else _text(doc) + f"\nwrote {args.out_png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
