"""planer-ps: dynamic photometric stereo on two (or three) frames from files (thesis chapter 4).

    planer-ps --image1 F --image2 F [--image3 F] --px-per-mm S
              (--shift-px D | --shift-counts N [--px-per-count 0.2425])
              [--zenith-deg 80] [--azimuths-deg 0,180[,150]] [--k1 K] [--radius-mm R]
              [--max-untrusted-column-fraction 0.02] [--max-highlight-fraction 0.5]
              [--light-positions-mm collimated|x,y,z;x,y,z] [--flat1 F --flat2 F --exposure-us T [--gain-db G]]
              [--json] [--csv FILE] [--png FILE]

Image columns run along the feed; the workpiece moves towards higher column index between
image 1 and image 2, so column j of image 1 is column j + D of image 2 (D from the encoder,
eq. 4.14-4.15).  With ``--radius-mm`` (knife radius; ``--cut-feed-mm-s`` and ``--rpm`` refine
the mark curvature) heights are in um, otherwise normalised to [-1, 1] as the thesis' were.
``--csv`` writes ``x_mm,height_um`` (``x_mm,height_normalised`` without a radius) for the
columns seen in both images, x from image 1's column 0.  Highlights (pixels at full scale, 255, or
4095 for 12-bit data in 16-bit files) are masked out of the reconstruction (``photometric``); the JSON
reports each image's ``saturated_fraction`` and the profile's ``filled_fraction``.  An image or pair is
refused only when more than ``--max-untrusted-column-fraction`` of its columns keep fewer than a quarter
of their rows out of the highlights, or the highlights cover more than ``--max-highlight-fraction`` of
it.  Lights at a finite distance (``--light-positions-mm``, the camera file's ``light_positions_mm``): eq. 4.7
with the light direction at each pixel; ``--flat1``/``--flat2`` (``planer-flat``: image 1's light for FLAT1,
the same camera, exposure and gain) divide each frame by its flat first (``near_light``).  Near lights without
flats: the JSON's ``warnings`` say what that costs.  Bad input: one line on stderr, exit 2.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from planer_tools.cli import png_path_problem, quiet_on_closed_pipe

__all__ = ["main"]

PROG = "planer-ps"
DEFAULT_MISMATCH_PX = (1.0, 2.0, 4.0, 8.0, 15.0)


class UsageError(Exception):
    """Bad command-line input: reported on one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise UsageError(message)


def _floats(text: str, name: str, count=None) -> tuple[float, ...]:
    try:
        vals = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise UsageError(f"{name} {text!r}: expected comma-separated numbers") from None
    if count is not None and len(vals) not in count:
        raise UsageError(f"{name} {text!r}: got {len(vals)} values; expected "
                         f"{' or '.join(str(c) for c in count)}")
    if not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{name} {text!r}: expected finite numbers")
    return vals


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Dynamic photometric stereo profile and cuttermarks "
                                       "from a photometric pair (thesis chapter 4).")
    p.add_argument("--image1", required=True, help="frame lit from the first azimuth (PNG/TIFF, 8/16 bit)")
    p.add_argument("--image2", required=True, help="frame lit from the second azimuth")
    p.add_argument("--image3", help="third frame (third azimuth): composite albedo spread (sec. 4.5)")
    p.add_argument("--px-per-mm", type=float, required=True, help="spatial resolution S_R [px/mm]")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--shift-px", type=float, help="displacement D of image 2 [px]")
    g.add_argument("--shift-counts", type=float, help="encoder counts between the triggers")
    p.add_argument("--px-per-count", type=float, default=0.2425, help="encoder calibration (sec. 4.6.1)")
    g3 = p.add_mutually_exclusive_group()
    g3.add_argument("--shift3-px", type=float, help="displacement of image 3 [px] (default 2 D)")
    g3.add_argument("--shift3-counts", type=float, help="encoder counts from image 1 to image 3")
    p.add_argument("--zenith-deg", type=float, default=80.0)
    p.add_argument("--azimuths-deg", default="0,180,150", help="azimuths of image 1, 2(, 3) from +x")
    p.add_argument("--k1", type=float, default=-0.11749, help="radial distortion (Appendix A; eq. 4.12)")
    p.add_argument("--dist", help="full Brown model k1,k2,p1,p2,k3 (eq. 4.11; overrides --k1)")
    p.add_argument("--focal-px", default="4602.48067,4606.12577", help="fx[,fy] (Appendix A)")
    p.add_argument("--principal-px", help="cx,cy (default: image centre)")
    p.add_argument("--radius-mm", type=float, help="knife radius: absolute heights from mark curvature")
    p.add_argument("--cut-feed-mm-s", type=float, help="cutting feed (with --rpm: ECAT mark curvature)")
    p.add_argument("--rpm", type=float, help="spindle speed while cutting")
    p.add_argument("--pitch-mm", type=float, help="desired pitch S of eq. 8.2 (default: mean width)")
    p.add_argument("--max-untrusted-column-fraction", type=float, default=None,
                   help="refuse when more of the columns keep < 1/4 of their rows out of highlights (default 0.02)")
    p.add_argument("--max-highlight-fraction", type=float, default=None,
                   help="refuse when highlights cover more of an image or pair (default 0.5)")
    p.add_argument("--mismatch-px", default=",".join(f"{m:g}" for m in DEFAULT_MISMATCH_PX),
                   help="mismatches for the robustness curve (Figures 4.14-4.15)")
    p.add_argument("--light-positions-mm", default="collimated",
                   help="'collimated' or each light's x,y,z [mm] in the camera frame on the surface, ';' between")
    p.add_argument("--flat1", help="flat of image 1's light (planer-flat), with --flat2")
    p.add_argument("--flat2", help="flat of image 2's light")
    p.add_argument("--exposure-us", type=float, help="the frames' exposure [us]: checked against the flats")
    p.add_argument("--gain-db", type=float, help="the frames' gain [dB]: checked against the flats when given")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--csv", help="write x_mm,height_um of the common region")
    p.add_argument("--png", help="plot of the profile, its marks and the mismatch curve")
    return p


def _read(path: str, flag: str, limits: dict) -> tuple[np.ndarray, int, float]:
    """(image, full-scale value, fraction of pixels at it); refused when too saturated."""
    import cv2
    from .saturation import saturation_report
    try:  # OpenCV's own warnings would add lines to stderr
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:
        pass
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise UsageError(f"{flag} {path}: cannot read the image (missing, unreadable or not "
                         "PNG/TIFF); expected an 8- or 16-bit grayscale PNG or TIFF")
    if img.ndim != 2:
        raise UsageError(f"{flag} {path}: {img.shape[2] if img.ndim == 3 else '?'} channels; "
                         "expected a single-channel (grayscale) image")
    if img.dtype not in (np.uint8, np.uint16):
        raise UsageError(f"{flag} {path}: {img.dtype} pixels; expected 8- or 16-bit")
    lo, hi = int(img.min()), int(img.max())
    if lo == hi:
        raise UsageError(f"{flag} {path}: every pixel is {lo} (no image of the surface); expected a lit, "
                         "exposed frame")
    full = np.iinfo(img.dtype).max if not (img.dtype == np.uint16 and hi <= 4095) else 4095   # 12-bit data
    rep = saturation_report(img, full, **limits)
    if not rep.usable:
        raise UsageError(rep.problem(f"{flag} {path}"))
    return img, full, rep.saturated_fraction


def _positive(value, flag):
    if value is None:
        return None
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{flag} {value:g}: expected a finite value > 0")
    return value


def _run(args) -> dict:
    from . import near_light
    from . import marks as marks_mod
    from . import photometric as ph

    s_r = _positive(args.px_per_mm, "--px-per-mm")
    _positive(args.px_per_count, "--px-per-count")
    if (args.shift3_px is not None or args.shift3_counts is not None) and not args.image3:
        raise UsageError("--shift3-px/--shift3-counts: given without --image3; expected them only with a third image")
    if (args.rpm is None) != (args.cut_feed_mm_s is None):
        raise UsageError("--rpm and --cut-feed-mm-s: one given without the other; expected both (the ECAT mark "
                         "curvature needs the feed per revolution) or neither")
    if (args.rpm is not None) and args.radius_mm is None:
        raise UsageError("--rpm/--cut-feed-mm-s: given without --radius-mm; expected the knife radius too")
    for flag in ("radius_mm", "cut_feed_mm_s", "rpm", "pitch_mm"):
        _positive(getattr(args, flag), "--" + flag.replace("_", "-"))
    if not 0 < args.zenith_deg < 90:
        raise UsageError(f"--zenith-deg {args.zenith_deg:g}: expected 0 < zenith < 90")
    az = _floats(args.azimuths_deg, "--azimuths-deg", (2, 3))
    if args.image3 and len(az) < 3:
        raise UsageError("--azimuths-deg: --image3 needs three azimuths (image 1, 2, 3)")
    focal = _floats(args.focal_px, "--focal-px", (1, 2))
    focal = (focal[0], focal[-1])
    principal = _floats(args.principal_px, "--principal-px", (2,)) if args.principal_px else None
    dist = _floats(args.dist, "--dist", (4, 5, 8)) if args.dist else (args.k1,)
    if not math.isfinite(args.k1):
        raise UsageError(f"--k1 {args.k1}: expected a finite number")
    mism = _floats(args.mismatch_px, "--mismatch-px")
    limits = {}
    for flag, key in (("max_untrusted_column_fraction", "max_untrusted_column_fraction"),
                      ("max_highlight_fraction", "max_masked_fraction")):
        v = getattr(args, flag)
        if v is not None:
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise UsageError(f"--{flag.replace('_', '-')} {v:g}: expected a fraction 0..1")
            limits[key] = v

    img1, full, sat1 = _read(args.image1, "--image1", limits)
    img2, full2, sat2 = _read(args.image2, "--image2", limits)
    img3, _, sat3 = _read(args.image3, "--image3", limits) if args.image3 else (None, None, None)
    full = max(full, full2)   # 12-bit detection per image: the larger scale if they disagree
    if img1.shape == img2.shape and np.array_equal(img1, img2):
        raise UsageError(f"--image2 {args.image2}: the same pixels as --image1; expected a frame under the "
                         "other light")
    for flag, path, img in (("--image2", args.image2, img2), ("--image3", args.image3, img3)):
        if img is not None and img.shape != img1.shape:
            raise UsageError(f"{flag} {path}: {img.shape[1]} x {img.shape[0]} px; expected "
                             f"{img1.shape[1]} x {img1.shape[0]} px like --image1")
        if img is not None and img.dtype != img1.dtype:
            raise UsageError(f"{flag} {path}: {img.dtype}; expected {img1.dtype} like --image1")
    width = img1.shape[1]
    if args.shift_px is not None:
        shift, what = args.shift_px, f"--shift-px {args.shift_px:g}"
    else:
        shift = args.shift_counts * args.px_per_count  # eq. 4.15 with S_R folded into px/count
        what = f"--shift-counts {args.shift_counts:g} ({shift:.1f} px)"
    if not math.isfinite(shift) or abs(shift) > width - 16:
        raise UsageError(f"{what}: larger than the {width}-px image allows; expected |D| <= "
                         f"{width - 16} px (at least 16 columns seen in both images)")
    if args.shift3_px is not None:
        shift3 = args.shift3_px
    elif args.shift3_counts is not None:
        shift3 = args.shift3_counts * args.px_per_count
    else:
        shift3 = 2.0 * shift  # frames triggered at equal encoder steps
    if img3 is not None and (not math.isfinite(shift3) or abs(shift3) > width - 16):
        raise UsageError(f"image 3 shift {shift3:g} px: larger than the {width}-px image allows; "
                         f"expected |D3| <= {width - 16} px (set --shift3-px)")

    cfg = ph.PSConfig(px_per_mm=s_r, zenith_deg=args.zenith_deg, azimuths_deg=az,
                      focal_px=focal, principal_px=principal, dist_coeffs=dist,
                      radius_mm=args.radius_mm, cut_feed_mm_s=args.cut_feed_mm_s, rpm=args.rpm,
                      pitch_mm=args.pitch_mm)
    geometry, flats = _lights_and_flats(args, az, img1, full)
    try:
        rec = near_light.make_reconstructor(cfg, img1.shape, geometry, flats, **limits)
        res = rec.pair(img1, img2, shift, full_dn=full)
        full1, full2 = rec.mismatch_profiles(img1, img2, shift, full)
        curve = ph.mismatch_curve(full1, full2, shift, mism, cfg)
        albedo = None
        if img3 is not None:
            albedo, _ = rec.albedo_sd(img1, img2, img3, shift, shift3)
    except ph.PSError as exc:
        raise UsageError(str(exc)) from None
    units = res.height_units
    out = {
        "height_units": units,
        "shift_px": round(shift, 4),
        "first_column": res.first_column,
        "samples": int(res.x_mm.size),
        "spacing_mm": 1.0 / s_r,
        "x_mm": [float(res.x_mm[0]), float(res.x_mm[-1])],
        "scale_um_per_ps_um": res.scale,
        "scale_spread": res.scale_spread,
        "marks": marks_mod.marks_as_dicts(res.marks, units),
        "mark_count": len(res.marks),
        "width_sd_mm": None if not math.isfinite(res.width_sd_mm) else round(res.width_sd_mm, 5),
        "pitch_ref_mm": args.pitch_mm if args.pitch_mm else (
            round(float(np.mean(res.marks.width_mm)), 5) if len(res.marks) else None),
        "rmax_um": None if res.rmax_um is None else round(res.rmax_um, 4),
        "rmax": round(res.rmax, 4),
        "saturated_fraction": [round(f, 5) for f in (sat1, sat2, sat3) if f is not None],
        "filled_fraction": round(res.filled_fraction, 5),
        "mismatch_corr": [{"mismatch_px": m, "corr": None if not math.isfinite(c) else round(c, 5)}
                          for m, c in curve],
    }
    if albedo is not None:
        out["albedo_sd"] = round(albedo, 5)
    out["lights"] = near_light.format_positions(geometry.positions_mm)
    out["flats"] = flats is not None
    warning = near_light.no_flats_warning(geometry, flats is not None)
    out["warnings"] = [warning] if warning else []
    out["_result"] = res
    out["_curve"] = curve
    return out


def _lights_and_flats(args, azimuths, img1, full: int):
    """(``near_light.LightGeometry``, (flat 1, flat 2) or None) from the flags; the flats checked against image 1
    (size, bit depth, light, exposure, gain, light positions)."""
    from . import flat_field, near_light
    try:
        positions = near_light.parse_light_positions(args.light_positions_mm, 2, "--light-positions-mm")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    geometry = near_light.LightGeometry(args.zenith_deg, tuple(azimuths), positions)
    if problem := geometry.problem():
        raise UsageError(f"--light-positions-mm: {problem} (--zenith-deg/--azimuths-deg)")
    if (args.flat1 is None) != (args.flat2 is None):
        raise UsageError("--flat1/--flat2: one given without the other; expected both (one flat per light) or neither")
    if args.flat1 is None:
        if args.exposure_us is not None or args.gain_db is not None:
            raise UsageError("--exposure-us/--gain-db: given without --flat1/--flat2; expected them only to check "
                             "flats")
        return geometry, None
    if args.exposure_us is None:
        raise UsageError("--flat1/--flat2: given without --exposure-us; expected the frames' exposure to check the "
                         "flats against")
    _positive(args.exposure_us, "--exposure-us")
    bits = {255: 8, 4095: 12}.get(full, 16)
    flats = []
    for k, flag in enumerate(("--flat1", "--flat2")):
        path = getattr(args, flag[2:])
        try:
            flat = flat_field.load_flat(path, flag)
            flat_field.check_flat(flat, f"{flag} {path}", shape=img1.shape, bits=bits, light_index=k,
                                  exposure_s=args.exposure_us * 1e-6, gain_db=args.gain_db, light_positions=positions)
        except flat_field.FlatError as exc:
            raise UsageError(str(exc)) from None
        flats.append(flat.mean_dn)
    return geometry, tuple(flats)


def _write_csv(path: str, res) -> None:
    head = "x_mm,height_um" if res.height_units == "um" else "x_mm,height_normalised"
    data = np.column_stack((res.x_mm, res.height))
    try:
        np.savetxt(path, data, delimiter=",", header=head, comments="", fmt="%.6f")
    except OSError as exc:
        raise UsageError(f"--csv {path}: cannot write ({exc.strerror or exc}); expected a "
                         "writable file path") from None


def _write_png(path: str, res, curve) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10.5, 6.5))
    a1.plot(res.x_mm, res.height, lw=0.8, color="tab:blue")
    mk = res.marks
    if len(mk):
        a1.plot(mk.x_mm, mk.bottom_um, "v", ms=4, color="tab:red", label="mark bottoms")
        cx = np.concatenate((mk.left_mm, mk.right_mm[-1:]))
        ch = np.concatenate((mk.left_um, mk.right_um[-1:]))
        a1.plot(cx, ch, "^", ms=4, color="tab:green", label="cusps")
        a1.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)   # off the data
    a1.set_xlabel("x from image 1 column 0 [mm]")
    a1.set_ylabel("height [um]" if res.height_units == "um" else "height (normalised)")
    a1.set_title(f"DPS profile, D = {res.shift_px:.2f} px, {len(mk)} marks")
    m = [c[0] for c in curve]
    c = [100 * c[1] for c in curve]
    a2.plot(m, c, "o-")
    a2.set_xlabel("registration mismatch [px]")
    a2.set_ylabel("correlation with matched profile [%]")
    a2.set_title("Robustness to mismatch (Figures 4.14-4.15)")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise UsageError(f"--png {path}: cannot write ({exc.strerror or exc}); expected a "
                         "writable file path") from None
    finally:
        plt.close(fig)


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    try:
        args = _parser().parse_args(argv)
        bad_png = png_path_problem("--png", args.png) if args.png else None
        if bad_png:
            raise UsageError(bad_png)
        out = _run(args)
        res, curve = out.pop("_result"), out.pop("_curve")
        if args.csv:
            _write_csv(args.csv, res)
        if args.png:
            _write_png(args.png, res, curve)
    except UsageError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    if args.json:
        print(json.dumps(out))
    else:
        units = out["height_units"]
        print(f"profile: {out['samples']} samples over {out['x_mm'][0]:.3f}-{out['x_mm'][1]:.3f} mm, "
              f"heights {units}, D = {out['shift_px']:g} px")
        print(f"marks: {out['mark_count']}, width SD (eq. 8.2) {out['width_sd_mm']} mm, "
              f"Rmax {out['rmax']} {'um' if units == 'um' else '(normalised)'}")
        if any(out["saturated_fraction"]):
            print("highlights: " + ", ".join(f"{100 * f:.2f} %" for f in out["saturated_fraction"])
                  + f" of the pixels saturated (masked out), {100 * out['filled_fraction']:.1f} % of the profile "
                  "filled along x")
        if "albedo_sd" in out:
            print(f"scaled composite albedo SD (sec. 4.5): {out['albedo_sd']}")
        print("mismatch px -> corr: " + ", ".join(f"{d['mismatch_px']:g}: {d['corr']}"
                                                  for d in out["mismatch_corr"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
