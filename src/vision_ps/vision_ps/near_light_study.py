"""How photometric stereo fares under lights at a finite distance, with and without flats (``near_light``).

Four-knife surfaces with run-outs (ECAT, chapter 3; 60 mm knives, 2 mm pitch, 1000 rpm) imaged by the camera
simulation (256 rows of 12 bits, 1 ms, 50 mm/s) under two lights at zenith 80 deg, azimuths 0 and 180 deg
from the field's centre: collimated, or point lights (LEDs with a cos^m fall-off about their axis) at each
distance.  Every pair is reconstructed three ways: as collimated lights (the estimator before near lights),
with the light positions but no flats (``near_light.model_flat``), and with the positions and flats
(``flat_sim``: mean of N target frames).  The estimator gets the frames, the light positions and the flats,
never the surface; the surface is used only to score it:

* profile correlation (eq. 4.13) with the true profile, both linearly detrended, and after an ISO 16610-21
  Gaussian high-pass (cut-off ``HIGHPASS_MM``);
* trough heights: the profile at each true mark bottom relative to the profile's mean within +-4 mm, one scale
  fitted (least squares on the high-passed profiles) for the PS output's nominal heights; rms error [um];
* per-knife run-out estimate: minus the mean of the knife's relative trough heights, relative to the knives'
  mean; worst error over the knives against the same figure of the true profile [um].

    python -m vision_ps.near_light_study [--distances-mm 300,500,1000] [--falloff 1] [--surfaces 3]
                                         [--pairs 2] [--flat-frames 16] [--moved-mm 0] [--seed 0] [--json]

``--moved-mm d``: light 0 was moved d mm further from the field centre after the flats were taken and the
camera file was not updated (the estimator keeps the old positions and flats): what a moved light costs.

prints one line per case, or one JSON object.  Pure numpy, no ROS.
"""
from __future__ import annotations

import json
import math
import sys

import numpy as np
from scipy.ndimage import gaussian_filter1d

from planer_tools.cli import OneLineArgumentParser

from . import camera_sim as cs
from . import photometric as ph
from .flat_sim import simulated_flats
from .integration import detrend
from .near_light import LightGeometry, make_reconstructor, positions_at_distance
from .ps_equations import correlation

__all__ = ["run_case", "run_study", "highpass", "score", "main", "HIGHPASS_MM", "LOCAL_MEAN_MM"]

HIGHPASS_MM = 8.0        # ISO 16610-21 Gaussian cut-off
LOCAL_MEAN_MM = 4.0      # trough heights relative to the profile's mean within +-4 mm
RADIUS_MM, PITCH_MM, RPM, KNIVES = 60.0, 2.0, 1000.0, 4
SPEED_MM_S, EXPOSURE_S, ROWS = 50.0, 1e-3, 256
FRAME_TRAVEL_MM = 12.0   # table travel between the frames of a pair (as the graph's)
RUNOUT_SD_UM = 3.0       # spread of the drawn run-outs
METHODS = ("collimated_model", "positions_no_flats", "positions_flats")


def highpass(z, spacing_mm: float, cutoff_mm: float = HIGHPASS_MM) -> np.ndarray:
    """z minus its ISO 16610-21 Gaussian mean line (weighting exp(-pi (x / (alpha lc))^2), alpha = sqrt(ln 2 / pi))."""
    alpha = math.sqrt(math.log(2.0) / math.pi)
    sigma = alpha * cutoff_mm / math.sqrt(2.0 * math.pi) / spacing_mm
    z = np.asarray(z, np.float64)
    return z - gaussian_filter1d(z, sigma, mode="reflect")


def _relative_troughs(x, z, bottoms_x):
    """Profile at each bottom minus its mean within +-LOCAL_MEAN_MM (bottoms that far inside the profile)."""
    out = []
    for xb in bottoms_x:
        win = (x >= xb - LOCAL_MEAN_MM) & (x <= xb + LOCAL_MEAN_MM)
        out.append(float(np.interp(xb, x, z)) - float(z[win].mean()))
    return np.asarray(out)


def score(x_mm, ps_um, true_um, bottoms_x, bottoms_knife) -> dict:
    """The figures of one reconstructed pair against the truth on the same x (module docstring)."""
    x = np.asarray(x_mm, np.float64)
    dx = float(np.mean(np.diff(x)))
    ps, tr = detrend(np.asarray(ps_um, np.float64)), detrend(np.asarray(true_um, np.float64))
    hp_ps, hp_tr = highpass(ps, dx), highpass(tr, dx)
    scale = float(np.dot(hp_ps, hp_tr) / np.dot(hp_ps, hp_ps))
    keep = (bottoms_x >= x[0] + LOCAL_MEAN_MM) & (bottoms_x <= x[-1] - LOCAL_MEAN_MM)
    bx, bk = bottoms_x[keep], bottoms_knife[keep]
    rel_ps, rel_tr = scale * _relative_troughs(x, ps, bx), _relative_troughs(x, tr, bx)
    knives = sorted(set(int(k) for k in bk))
    est = np.array([-rel_ps[bk == k].mean() for k in knives])
    tru = np.array([-rel_tr[bk == k].mean() for k in knives])
    err = (est - est.mean()) - (tru - tru.mean())
    return {"corr": correlation(ps, tr), "corr_highpass": correlation(hp_ps, hp_tr),
            "trough_rms_um": float(np.sqrt(np.mean((rel_ps - rel_tr) ** 2))), "troughs": int(bx.size),
            "runout_worst_um": float(np.max(np.abs(err))), "knives": len(knives),
            "true_runout_range_um": float(np.ptp(tru))}


def _surface(seed: int):
    from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
    rng = np.random.default_rng([seed, 31])
    runouts_um = rng.normal(0.0, RUNOUT_SD_UM, KNIVES)
    runouts_um -= runouts_um[0]
    feed = PITCH_MM * KNIVES * RPM / 60.0
    surface = simulate_surface(CuttingParams(tuple(RADIUS_MM + r * 1e-3 for r in runouts_um), feed, RPM),
                               revs=int(math.ceil(200.0 / (feed * 60.0 / RPM))))
    x, h = resample_uniform(surface, 0.005)
    t = surface.marks
    own = ~(np.isclose(t.x_mm, t.left_mm, atol=1e-9) | np.isclose(t.x_mm, t.right_mm, atol=1e-9))
    return x, h, np.asarray(t.x_mm)[own], np.asarray(t.knife)[own]


def run_case(distance_mm: float | None, *, falloff: float = 1.0, surfaces: int = 3, pairs: int = 2,
             flat_frames: int = 16, seed: int = 0, moved_mm: float = 0.0) -> dict:
    """All three methods on the same frames of ``surfaces`` x ``pairs`` pairs; ``distance_mm`` None: collimated;
    ``moved_mm``: light 0 renders that much further out than the positions and flats say."""
    cam = cs.CameraConfig(height_px=ROWS, bits=12).validate()
    geometry = LightGeometry(80.0, (0.0, 180.0, 150.0),
                             None if distance_mm is None else positions_at_distance(distance_mm, 80.0, (0.0, 180.0)))
    lights = cs.LightConfig(80.0, (0.0, 180.0), (1.0, 1.0), geometry.positions_mm, falloff)
    rig = lights                          # what renders the pairs: the lights as they are now
    if moved_mm and distance_mm is not None:
        moved = positions_at_distance(distance_mm + moved_mm, 80.0, (0.0,)) + geometry.positions_mm[1:]
        rig = cs.LightConfig(80.0, (0.0, 180.0), (1.0, 1.0), moved, falloff)
    step = int(round(FRAME_TRAVEL_MM / cam.mm_per_count))
    shift_px = step * cam.px_per_count
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, zenith_deg=80.0, azimuths_deg=(0.0, 180.0))
    shape = (cam.height_px, cam.width_px)
    recs = {"collimated_model": make_reconstructor(cfg, shape),
            "positions_no_flats": make_reconstructor(cfg, shape, geometry)}
    scores = {m: [] for m in METHODS}
    for s in range(surfaces):
        x, h, bx, bk = _surface(seed + s)
        cam_seed = 1000 + seed + s
        scene = cs.make_scene(x, h, camera=cam, species="oak", lights=lights, exposure_s=EXPOSURE_S, seed=seed + s)
        sim = cs.CameraSim(scene, cam, rig, seed=cam_seed)
        flats = simulated_flats(cam, lights, exposure_s=EXPOSURE_S, gain_db=None, camera_seed=cam_seed,
                                frames=flat_frames, noise_seed=seed + s)
        recs["positions_flats"] = make_reconstructor(cfg, shape, geometry, [f.mean_dn for f in flats])
        table0 = x[0] + 10.0 - sim.view_range_mm(0.0, SPEED_MM_S * EXPOSURE_S)[0]
        for k in range(pairs):
            c0 = int(math.ceil((table0 + k * 2.5 * cam.fov_mm) / cam.mm_per_count))
            f1 = sim.frame(c0, 0, speed_mm_s=SPEED_MM_S, exposure_s=EXPOSURE_S)
            f2 = sim.frame(c0 + step, 1, speed_mm_s=SPEED_MM_S, exposure_s=EXPOSURE_S)
            truth_cache = None
            for m in METHODS:
                res = recs[m].pair(f1.image, f2.image, shift_px, find_marks=False)
                if truth_cache is None:
                    xw = sim.workpiece_x_mm(res.x_mm, f1.table_mm)     # the truth where image 1 looked
                    order = np.argsort(xw)
                    truth_cache = (xw[order], np.interp(xw[order], x, h), order)
                xw_s, true_h, order = truth_cache
                scores[m].append(score(xw_s, res.height_ps_um[order], true_h, bx, bk))
    out = {"lights": "collimated" if distance_mm is None else f"point lights at {distance_mm:g} mm",
           "distance_mm": distance_mm, "falloff_exponent": falloff if distance_mm is not None else None,
           "light0_moved_mm": moved_mm if distance_mm is not None else 0.0,
           "pairs": surfaces * pairs, "flat_frames": flat_frames,
           "flat_noise_rel_of_mean": flats[0].report()["noise_rel_of_mean"]}
    for m in METHODS:
        sc = scores[m]
        out[m] = {"corr_min": min(v["corr"] for v in sc), "corr_max": max(v["corr"] for v in sc),
                  "corr_highpass_min": min(v["corr_highpass"] for v in sc),
                  "trough_rms_um_max": max(v["trough_rms_um"] for v in sc),
                  "runout_worst_um_max": max(v["runout_worst_um"] for v in sc),
                  "true_runout_range_um": [min(v["true_runout_range_um"] for v in sc),
                                           max(v["true_runout_range_um"] for v in sc)]}
    return out


def run_study(distances_mm=(300.0, 500.0, 1000.0), **kwargs) -> dict:
    cases = [run_case(None, **kwargs)] + [run_case(d, **kwargs) for d in distances_mm]
    return {"study": "near_light", "bars": {"corr_min": 0.99, "runout_worst_um_max": 0.1}, "cases": cases}


def _line(case: dict) -> str:
    def f(m):
        v = case[m]
        return (f"corr {v['corr_min']:.3f}-{v['corr_max']:.3f}, high-pass >= {v['corr_highpass_min']:.3f}, troughs "
                f"{v['trough_rms_um_max']:.3f} um, run-out {v['runout_worst_um_max']:.3f} um")
    moved = f" (light 0 moved {case['light0_moved_mm']:g} mm since the flats)" if case.get("light0_moved_mm") else ""
    return (f"{case['lights']}{moved}: as collimated: {f('collimated_model')}; positions, no flats: "
            f"{f('positions_no_flats')}; positions + flats: {f('positions_flats')}")


def main(argv=None) -> int:
    p = OneLineArgumentParser(prog="python -m vision_ps.near_light_study", description=__doc__.split("\n")[0])
    p.add_argument("--distances-mm", default="300,500,1000", help="light distances from the field centre [mm]")
    p.add_argument("--falloff", type=float, default=1.0, help="LED fall-off exponent m of cos^m (0: none)")
    p.add_argument("--surfaces", type=int, default=3, help="surfaces (run-out draws) per case")
    p.add_argument("--pairs", type=int, default=2, help="pairs per surface")
    p.add_argument("--flat-frames", type=int, default=16, help="target frames per flat")
    p.add_argument("--moved-mm", type=float, default=0.0, help="light 0 moved this far out after the flats")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    try:
        dists = tuple(float(v) for v in args.distances_mm.split(","))
    except ValueError:
        dists = ()
    problems = [(dists and all(100.0 <= d <= 1e5 for d in dists),
                 f"--distances-mm {args.distances_mm!r}: expected comma-separated distances 100..100000 mm"),
                (0.0 <= args.falloff <= 50.0, f"--falloff {args.falloff:g}: expected 0..50"),
                (1 <= args.surfaces <= 50, f"--surfaces {args.surfaces}: expected 1..50"),
                (1 <= args.pairs <= 3, f"--pairs {args.pairs}: expected 1..3"),
                (2 <= args.flat_frames <= 1000, f"--flat-frames {args.flat_frames}: expected 2..1000"),
                (-50.0 <= args.moved_mm <= 50.0, f"--moved-mm {args.moved_mm:g}: expected -50..50 mm")]
    for ok, message in problems:
        if not ok:
            print(f"near_light_study: {message}", file=sys.stderr)
            return 2
    kwargs = dict(falloff=args.falloff, surfaces=args.surfaces, pairs=args.pairs, flat_frames=args.flat_frames,
                  seed=args.seed)
    if args.moved_mm:                     # the moved light only: no collimated case beside
        out = {"study": "near_light", "cases": [run_case(d, moved_mm=args.moved_mm, **kwargs) for d in dists]}
    else:
        out = run_study(dists, **kwargs)
    if args.json:
        print(json.dumps(out))
    else:
        for case in out["cases"]:
            print(_line(case))
    return 0


if __name__ == "__main__":
    sys.exit(main())
