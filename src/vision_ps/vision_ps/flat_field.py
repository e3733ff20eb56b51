"""Flat-field calibration for photometric stereo under real lights (``near_light``): flats, their file, checks.

A flat is the mean of N frames of a flat, uniform, matte white target taken with the same camera, light,
exposure and gain as the photometric pairs, one flat per light.  It measures F_k = rho_t E_k s_kz per pixel
(irradiance, the light's direction to the surface normal, vignetting, PRNU, the light's strength), which
``near_light.NearLightReconstructor`` divides out of each frame before eq. 4.7.  The flat file (``.npz``) keeps
the mean in DN (float32) and what it was taken with: light index, exposure, gain, bits, the light positions
and its noise, so that a flat that does not belong to the frames is refused with one line (``check_flat``).

    planer-flat --light 0 --exposure-us 1000 [--gain-db 0] [--light-positions-mm P] --out flat1.npz FRAME ...

writes the flat of the frames given and prints its report (JSON): mean, range, temporal noise per frame and of
the mean.  How to take flats on a rig: ``docs/vision/flats.md``.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass

import numpy as np

from planer_tools.cli import OneLineArgumentParser, output_path_problem

__all__ = ["Flat", "FlatError", "calibrate", "save_flat", "load_flat", "check_flat", "frame_bits", "main",
           "configured_lights", "frame_problem",
           "EXPOSURE_TOLERANCE", "POSITION_TOLERANCE_MM", "MIN_FRAMES"]

# Relative: a set-up change (another exposure, pulse or gain step) is 10 % or more, while a strobe driver's
# jitter moves a 20 us pulse's lit time by 1-2 %; a ratio error constant along the field only tilts the
# profile (removed with the form), so the check is for the set-up, not for the pulse-to-pulse light.
EXPOSURE_TOLERANCE = 0.05
POSITION_TOLERANCE_MM = 1.0   # a light moved by more since the flats: retake them
MIN_FRAMES = 2                # the temporal noise needs two frames
FORMAT = "planer-flat-1"


class FlatError(ValueError):
    """A flat that cannot be made or does not belong to the frames: what, where, expected."""


@dataclass(frozen=True)
class Flat:
    """A flat field: the mean target frame [DN] and what it was taken with."""

    mean_dn: np.ndarray            # float32, the frames' shape
    light_index: int
    frames: int
    exposure_s: float
    gain_db: float                 # NaN: not recorded
    bits: int                      # 8, 12 or 16 (12-bit data in 16-bit frames)
    light_positions_mm: str        # near_light.format_positions form, or "collimated"
    noise_dn: float                # temporal noise of one target frame (rms over pixels)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.mean_dn.shape)

    def report(self) -> dict:
        m = self.mean_dn
        level = float(m.mean())
        of_mean = self.noise_dn / math.sqrt(self.frames)
        return {"light_index": self.light_index, "frames": self.frames, "width_px": int(m.shape[1]),
                "height_px": int(m.shape[0]), "bits": self.bits, "exposure_s": self.exposure_s,
                "gain_db": None if not math.isfinite(self.gain_db) else self.gain_db,
                "light_positions_mm": self.light_positions_mm, "mean_dn": round(level, 3),
                "min_dn": round(float(m.min()), 3), "max_dn": round(float(m.max()), 3),
                "max_over_min": round(float(m.max() / m.min()), 5),
                "noise_dn_per_frame": round(self.noise_dn, 4), "noise_dn_of_mean": round(of_mean, 4),
                "noise_rel_of_mean": round(of_mean / level, 6),
                "noise_rel_of_column_mean": round(of_mean / level / math.sqrt(m.shape[0]), 7)}


def frame_bits(image) -> int:
    """8 for uint8; 12 for uint16 frames holding at most 4095 (the camera's 12-bit mode), else 16."""
    img = np.asarray(image)
    if img.dtype == np.uint8:
        return 8
    return 12 if int(img.max()) <= 4095 else 16


def calibrate(frames, light_index: int, exposure_s: float, gain_db: float = math.nan,
              light_positions_mm: str = "collimated", where: str = "frames") -> Flat:
    """The flat of a stack of target frames: their mean and their temporal noise.  Refused (FlatError) when
    the frames differ in size or type, fewer than ``MIN_FRAMES``, any pixel at full scale, or a pixel unlit."""
    imgs = [np.asarray(f) for f in frames]
    if len(imgs) < MIN_FRAMES:
        raise FlatError(f"{where}: {len(imgs)} target frame(s); expected at least {MIN_FRAMES} (the noise needs two)")
    first = imgs[0]
    if first.ndim != 2 or first.dtype not in (np.uint8, np.uint16):
        raise FlatError(f"{where}: frame 1 is {first.dtype} of shape {first.shape}; expected 8- or 16-bit grayscale")
    for k, im in enumerate(imgs[1:], start=2):
        if im.shape != first.shape or im.dtype != first.dtype:
            raise FlatError(f"{where}: frame {k} is {im.dtype} {im.shape[1] if im.ndim > 1 else '?'} x {im.shape[0]} "
                            f"px; expected {first.dtype} {first.shape[1]} x {first.shape[0]} px like frame 1")
    if not (math.isfinite(exposure_s) and exposure_s > 0):
        raise FlatError(f"exposure: got {exposure_s!r} s; expected the target frames' exposure > 0")
    bits = max(frame_bits(im) for im in imgs)
    full = (1 << bits) - 1
    stack = np.stack(imgs).astype(np.float32)
    clipped = int(np.count_nonzero(stack >= full))
    if clipped:
        raise FlatError(f"{where}: {clipped} pixels at full scale {full}; expected none (a shorter exposure or less "
                        "gain for the target and the pairs alike, or a greyer target)")
    mean = stack.mean(axis=0)
    if not float(mean.min()) > 0:
        raise FlatError(f"{where}: {int(np.count_nonzero(mean <= 0))} pixels dark in every frame; expected the "
                        "target lit across the whole field")
    noise = float(np.sqrt(np.mean(stack.var(axis=0, ddof=1))))
    return Flat(mean.astype(np.float32), int(light_index), len(imgs), float(exposure_s), float(gain_db), bits,
                str(light_positions_mm), noise)


def save_flat(path: str, flat: Flat) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, format=FORMAT, mean_dn=flat.mean_dn, light_index=flat.light_index,
                            frames=flat.frames, exposure_s=flat.exposure_s, gain_db=flat.gain_db, bits=flat.bits,
                            light_positions_mm=flat.light_positions_mm, noise_dn=flat.noise_dn)


def load_flat(path: str, where: str = "flat") -> Flat:
    """A flat file written by ``save_flat`` (``planer-flat``); FlatError when it cannot be one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != FORMAT:
                raise KeyError("format")
            flat = Flat(np.asarray(z["mean_dn"], np.float32), int(z["light_index"]), int(z["frames"]),
                        float(z["exposure_s"]), float(z["gain_db"]), int(z["bits"]), str(z["light_positions_mm"]),
                        float(z["noise_dn"]))
    except FileNotFoundError:
        raise FlatError(f"{where} {path}: no such file; expected a flat written by planer-flat") from None
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise FlatError(f"{where} {path}: not a flat file ({type(exc).__name__}: {exc}); expected a .npz written by "
                        "planer-flat") from None
    if flat.mean_dn.ndim != 2 or not (np.all(np.isfinite(flat.mean_dn)) and float(flat.mean_dn.min()) > 0):
        raise FlatError(f"{where} {path}: the mean frame has non-positive or non-finite pixels; expected a lit target")
    return flat


def check_flat(flat: Flat, where: str, *, shape, bits: int, light_index: int, exposure_s: float | None = None,
               gain_db: float | None = None, light_positions=None) -> None:
    """Refuse (FlatError, one line) a flat that does not belong to these frames: size, bit depth, light,
    exposure (and gain, when both are known), light positions (``near_light`` tuples or None = collimated)."""
    from .near_light import format_positions, parse_light_positions
    if flat.shape != tuple(shape):
        raise FlatError(f"{where}: {flat.shape[1]} x {flat.shape[0]} px; expected {shape[1]} x {shape[0]} px like the "
                        "frames (the same camera and region of interest)")
    if flat.bits != bits:
        raise FlatError(f"{where}: taken with {flat.bits}-bit frames; expected {bits}-bit like the frames")
    if flat.light_index != light_index:
        raise FlatError(f"{where}: taken under light {flat.light_index}; expected light {light_index} (flat 1 is image "
                        "1's light 0, flat 2 image 2's light 1)")
    if exposure_s is not None and abs(flat.exposure_s - exposure_s) > EXPOSURE_TOLERANCE * exposure_s:
        raise FlatError(f"{where}: taken at an exposure of {flat.exposure_s * 1e6:g} us; expected the frames' "
                        f"{exposure_s * 1e6:g} us (within {100 * EXPOSURE_TOLERANCE:g} %): retake the flats with the "
                        "pairs' exposure")
    if gain_db is not None and math.isfinite(flat.gain_db) and abs(flat.gain_db - gain_db) > 0.05:
        raise FlatError(f"{where}: taken at {flat.gain_db:g} dB gain; expected the frames' {gain_db:g} dB")
    mine = parse_light_positions(flat.light_positions_mm, where=f"{where} light_positions_mm")
    if (mine is None) != (light_positions is None):
        raise FlatError(f"{where}: taken with lights {flat.light_positions_mm!r}; expected "
                        f"{format_positions(light_positions)!r} as configured")
    if mine is not None:
        a, b = np.asarray(mine[light_index]), np.asarray(light_positions[light_index])
        if float(np.linalg.norm(a - b)) > POSITION_TOLERANCE_MM:
            raise FlatError(f"{where}: taken with light {light_index} at {tuple(round(float(v), 1) for v in a)} mm; "
                            f"the camera file puts it at {tuple(round(float(v), 1) for v in b)} mm: a light moved, "
                            "retake the flats")


def configured_lights(light_positions_mm: str, zenith_deg: float, azimuths_deg, flat1: str, flat2: str, shape,
                      bits: int):
    """(``near_light.LightGeometry``, (flat 1, flat 2) or None) of a node's parameters ``light_positions_mm``,
    ``flat1``, ``flat2``; ValueError (one line) for bad positions, one flat alone, or a flat of another size,
    bit depth (8 or ``bits``), light or light positions."""
    from .near_light import LightGeometry, parse_light_positions
    positions = parse_light_positions(light_positions_mm, 2, "parameter light_positions_mm")
    geometry = LightGeometry(zenith_deg, tuple(azimuths_deg), positions)
    if problem := geometry.problem():
        raise ValueError(f"parameter light_positions_mm: {problem}")
    if not flat1 and not flat2:
        return geometry, None
    if not (flat1 and flat2):
        raise ValueError("parameters flat1/flat2: one given without the other; expected both (one flat per light) "
                         "or neither")
    flats = []
    for k, path in enumerate((flat1, flat2)):
        flat = load_flat(path, f"parameter flat{k + 1} =")
        check_flat(flat, f"parameter flat{k + 1} = {path}", shape=shape, bits=flat.bits if flat.bits in (8, bits)
                   else bits, light_index=k, light_positions=positions)
        flats.append(flat)
    return geometry, tuple(flats)


def frame_problem(flats, image, bits: int, exposure_s: float, geometry) -> str:
    """Why ``flats`` do not belong to a frame (its bit depth: 8 for mono8, else ``bits``; its exposure), or ""."""
    if flats is None:
        return ""
    depth = 8 if np.asarray(image).dtype == np.uint8 else bits
    for k, flat in enumerate(flats):
        try:
            check_flat(flat, f"flat{k + 1}", shape=flat.shape, bits=depth, light_index=k, exposure_s=exposure_s,
                       light_positions=geometry.positions_mm)
        except FlatError as exc:
            return str(exc)
    return ""


def main(argv=None) -> int:
    import cv2
    from .near_light import format_positions, parse_light_positions
    p = OneLineArgumentParser(prog="planer-flat", description="Flat field of one light from frames of a flat "
                                                               "uniform (matte white) target.")
    p.add_argument("frames", nargs="+", metavar="FRAME", help="target frames (PNG/TIFF, 8/16 bit), one light")
    p.add_argument("--light", type=int, required=True, help="the light they were taken under (0, 1: image 1, 2)")
    p.add_argument("--exposure-us", type=float, required=True, help="their exposure (the pairs' own) [us]")
    p.add_argument("--gain-db", type=float, default=math.nan, help="their gain (the pairs' own) [dB]")
    p.add_argument("--light-positions-mm", default="collimated", help="the camera file's light positions")
    p.add_argument("--out", required=True, help="flat file to write (.npz)")
    args = p.parse_args(argv)
    try:
        if not 0 <= args.light <= 2:
            raise FlatError(f"--light {args.light}: expected 0, 1 or 2")
        if problem := output_path_problem("--out", args.out):
            raise FlatError(problem)
        positions = format_positions(parse_light_positions(args.light_positions_mm, where="--light-positions-mm"))
        imgs = []
        for path in args.frames:
            img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
            if img is None or img.ndim != 2:
                raise FlatError(f"{path}: cannot read a grayscale image; expected an 8- or 16-bit grayscale PNG/TIFF")
            imgs.append(img)
        flat = calibrate(imgs, args.light, args.exposure_us * 1e-6, args.gain_db, positions)
        save_flat(args.out, flat)
    except (FlatError, ValueError, OSError) as exc:
        print(f"planer-flat: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"flat": args.out, **flat.report()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
