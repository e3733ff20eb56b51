"""Photometric stereo under lights at a finite distance (near-light PS): geometry and eq. 4.7 per pixel.

A rig's lights stand a few hundred mm from the 52 mm field, so the direction to each light and its
irradiance change across the field, oppositely for the two lights of a pair.  The camera file gives each
light's position in the *camera frame on the surface*: origin where the optical axis meets the workpiece
surface, x along the image columns (the feed direction), y along the rows, z towards the camera (mm), the
frame of ``lighting``; or ``collimated`` (distant lights at ``zenith_deg``/``azimuths_deg``).

Lambert (eq. 4.1) under a point light at L seen from the surface point P = (x, y, 0):
I = rho E(P) max(0, n.s(P)) with s = (L - P) / |L - P| and E = I_o / |L - P|^2 (times an LED's angular
fall-off).  A flat of a flat uniform target (``flat_field``) measures F_k = rho_t E_k s_kz per pixel (and
the lens' vignetting, the sensor's PRNU and the light's own strength), so J_k = I_k / F_k = (rho / rho_t)
(1 - p t_k - q u_k) / N with t_k = s_kx / s_kz = (L_kx - x) / L_kz.  On the planed cylinder (q = 0,
section 4.2.2) the ratio of the two lights gives eq. 4.7 with the light direction at each pixel:

    p = (J2 - J1) / (J2 t1 - J1 t2)                                                 (eq. 4.7, per pixel)

which is eq. 4.7 for collimated lights (t_k = tan sigma cos tau_k).  Image 2 sees the point of image 1's
column j at column j + D (eq. 4.14-4.15), so t2 is taken there.  Without flats the irradiance is modelled
from the positions alone, isotropic point sources of equal strength (``model_flat``): what that leaves
uncorrected (an LED's angular fall-off, unequal lights) is what the flats are for.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from . import photometric as ph
from .lighting import light_direction
from .registration import overlap
from .saturation import HighlightError, full_scale_dn

__all__ = ["COLLIMATED", "LightGeometry", "parse_light_positions", "positions_at_distance",
           "format_positions", "near_gradient", "model_flat", "pixel_positions_mm", "NearLightReconstructor",
           "make_reconstructor", "no_flats_warning", "ANGLE_TOLERANCE_DEG"]

COLLIMATED = "collimated"
ANGLE_TOLERANCE_DEG = 2.0   # positions and zenith/azimuths must describe the same lights (seen from the centre)


@dataclass(frozen=True)
class LightGeometry:
    """Where the lights are: ``positions_mm`` one (x, y, z) per light in the camera frame on the surface
    (module docstring), or None for collimated lights at ``zenith_deg``/``azimuths_deg``."""

    zenith_deg: float = 80.0
    azimuths_deg: tuple = (0.0, 180.0, 150.0)
    positions_mm: tuple | None = None

    @property
    def near(self) -> bool:
        return self.positions_mm is not None

    def slope_ratio(self, light: int, x_mm) -> np.ndarray:
        """t = s_x / s_z of ``light`` at image x ``x_mm`` from the optical axis (module docstring)."""
        x = np.asarray(x_mm, np.float64)
        if self.positions_mm is None:
            s = light_direction(self.zenith_deg, self.azimuths_deg[light])
            return np.full(x.shape, s[0] / s[2])
        lx, _, lz = self.positions_mm[light]
        return (lx - x) / lz

    def vectors(self, light: int, x_mm, y_mm):
        """(s_x, s_y, s_z, relative irradiance E r0^2 / r^2) at the surface points (x, y, 0), float32:
        collimated lights give their one direction and E = 1."""
        x = np.asarray(x_mm, np.float64)
        y = np.asarray(y_mm, np.float64)
        if self.positions_mm is None:
            s = light_direction(self.zenith_deg, self.azimuths_deg[light])
            return tuple(np.full(x.shape, v, np.float32) for v in (s[0], s[1], s[2], 1.0))
        lx, ly, lz = self.positions_mm[light]
        dx, dy = lx - x, ly - y
        r2 = dx * dx + dy * dy + lz * lz
        r = np.sqrt(r2)
        e = (lx * lx + ly * ly + lz * lz) / r2          # 1/r^2, 1 at the field centre
        return tuple(a.astype(np.float32) for a in (dx / r, dy / r, lz / r, e))

    def falloff(self, light: int, x_mm, y_mm, exponent: float) -> np.ndarray:
        """An LED's angular fall-off cos^m(theta) about its axis, aimed at the field centre (1 there)."""
        x = np.asarray(x_mm, np.float64)
        if self.positions_mm is None or not exponent:
            return np.ones(x.shape, np.float32)
        lvec = np.asarray(self.positions_mm[light], np.float64)
        d = np.stack([x - lvec[0], np.asarray(y_mm, np.float64) - lvec[1], np.full(x.shape, -lvec[2])], -1)
        cos_t = (d @ (-lvec / np.linalg.norm(lvec))) / np.linalg.norm(d, axis=-1)
        return np.power(np.clip(cos_t, 0.0, 1.0), float(exponent)).astype(np.float32)

    def problem(self) -> str | None:
        """Why positions and the zenith/azimuths disagree (seen from the field centre), or None."""
        if self.positions_mm is None:
            return None
        for k, pos in enumerate(self.positions_mm[:len(self.azimuths_deg)]):
            x, y, z = pos
            zen = math.degrees(math.atan2(math.hypot(x, y), z))
            az = math.degrees(math.atan2(y, x))
            daz = abs((az - self.azimuths_deg[k] + 180.0) % 360.0 - 180.0)
            if abs(zen - self.zenith_deg) > ANGLE_TOLERANCE_DEG or daz > ANGLE_TOLERANCE_DEG:
                return (f"light {k} at ({x:g}, {y:g}, {z:g}) mm is at zenith {zen:.1f}, azimuth {az:.1f} deg from "
                        f"the field centre; zenith_deg/azimuths_deg say {self.zenith_deg:g}, "
                        f"{self.azimuths_deg[k]:g} deg; expected the same lights within {ANGLE_TOLERANCE_DEG:g} deg")
        return None


def parse_light_positions(text, lights: int | None = None, where: str = "light_positions_mm") -> tuple | None:
    """``collimated`` (or empty) -> None; ``x,y,z;x,y,z[;x,y,z]`` (mm) -> ((x, y, z), ...).  Raises ValueError
    naming ``where`` for anything else (``lights``: at least that many positions)."""
    s = str(text).strip()
    if s.lower() in ("", COLLIMATED):
        return None
    out = []
    for part in s.split(";"):
        try:
            v = tuple(float(t) for t in part.split(","))
        except ValueError:
            v = ()
        if len(v) != 3 or not all(math.isfinite(a) for a in v):
            raise ValueError(f"{where} {text!r}: {part.strip()!r} is not x,y,z; expected '{COLLIMATED}' or "
                             "x,y,z;x,y,z[;x,y,z] in mm (camera frame on the surface, z towards the camera)")
        if not v[2] > 0:
            raise ValueError(f"{where} {text!r}: light {len(out)} at z = {v[2]:g} mm; expected z > 0 (above the "
                             "surface, towards the camera)")
        out.append(v)
    if len(out) < 2 or (lights is not None and len(out) < lights):
        need = max(2, lights or 2)
        raise ValueError(f"{where} {text!r}: {len(out)} position(s); expected one per light ({need})")
    return tuple(out)


def positions_at_distance(distance_mm: float, zenith_deg: float, azimuths_deg) -> tuple:
    """Each light ``distance_mm`` from the field centre at ``zenith_deg`` and its azimuth."""
    return tuple(tuple(float(distance_mm * c) for c in light_direction(zenith_deg, a)) for a in azimuths_deg)


def format_positions(positions) -> str:
    """The camera-file / command-line form of ``positions`` (``collimated`` for None)."""
    if positions is None:
        return COLLIMATED
    return ";".join(",".join(f"{c:.4f}" for c in p) for p in positions)


def near_gradient(j1, j2, t1, t2) -> np.ndarray:
    """p = (J2 - J1) / (J2 t1 - J1 t2) (eq. 4.7 with the light direction per pixel, module docstring)."""
    j1, j2 = np.asarray(j1, np.float64), np.asarray(j2, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = (j2 - j1) / (j2 * t1 - j1 * t2)
    return np.where(np.isfinite(p), p, 0.0)


def pixel_positions_mm(shape, camera_matrix, dist_coeffs, px_per_mm: float):
    """(x, y) on the surface [mm from the optical axis] that every raw (distorted) pixel looks at."""
    rows, cols = shape
    jj, ii = np.meshgrid(np.arange(cols, dtype=np.float64), np.arange(rows, dtype=np.float64))
    pts = np.stack([jj.ravel(), ii.ravel()], axis=1).reshape(-1, 1, 2)
    k = np.asarray(camera_matrix, np.float64)
    und = cv2.undistortPoints(pts, k, np.asarray(dist_coeffs, np.float64), P=k).reshape(rows, cols, 2)
    return (und[..., 0] - k[0, 2]) / px_per_mm, (und[..., 1] - k[1, 2]) / px_per_mm


def model_flat(geometry: LightGeometry, light: int, x_mm, y_mm) -> np.ndarray:
    """The flat that isotropic point lights of equal strength would give: E s_z, 1 at the field centre."""
    _, _, sz, e = geometry.vectors(light, x_mm, y_mm)
    _, _, sz0, _ = geometry.vectors(light, np.zeros(1), np.zeros(1))
    return (sz * e / sz0[0]).astype(np.float32)


class NearLightReconstructor(ph.Reconstructor):
    """``photometric.Reconstructor`` with each frame divided by its light's flat, pixel by pixel, before the
    column averages (eq. 4.8), and eq. 4.7 solved with the light direction at each column (module docstring).

    ``flats``: (flat of light 0, flat of light 1) as float arrays of the frame's shape, or None: near lights
    then divide by ``model_flat``.  Highlights are found on the raw frames (their full scale)."""

    def __init__(self, config: ph.PSConfig, shape, geometry: LightGeometry, flats=None, **kwargs):
        super().__init__(config, shape, **kwargs)
        if problem := geometry.problem():
            raise ph.PSError(f"light_positions_mm: {problem}")
        self.geometry = geometry
        x, y = pixel_positions_mm(self.shape, self.camera_matrix, config.dist_vector(), config.px_per_mm)
        if flats is None:
            flats = (model_flat(geometry, 0, x, y), model_flat(geometry, 1, x, y))
        self.flats = []
        for k, f in enumerate(flats):
            f = np.asarray(f, np.float32)
            if f.shape != self.shape:
                raise ph.PSError(f"flat {k + 1}: got {f.shape[1]} x {f.shape[0]} px; expected {self.shape[1]} x "
                                 f"{self.shape[0]} px like the frames")
            if not (np.all(np.isfinite(f)) and float(f.min()) > 0):
                raise ph.PSError(f"flat {k + 1}: {np.count_nonzero(~(f > 0))} pixels <= 0 or not finite; expected "
                                 "a lit target in every pixel")
            self.flats.append(f)

    def flat_fielded(self, image, light: int) -> np.ndarray:
        """J = I / F (float32) of a frame under light 0 or 1."""
        return np.asarray(image, np.float32) / self.flats[light]

    def eq_4_7(self, i1, i2, first: int, shift_px: float):
        """Eq. 4.7 per pixel: t1 at image 1's columns from ``first``, t2 at image 2's (D further)."""
        cols = np.arange(first, first + np.asarray(i1).size, dtype=np.float64)
        t1 = self.geometry.slope_ratio(0, self._x_at(cols))
        t2 = self.geometry.slope_ratio(1, self._x_at(cols + shift_px))
        return near_gradient(i1, i2, t1, t2)

    def _x_at(self, cols):
        """Image x [mm from the optical axis] of undistorted columns."""
        return (np.asarray(cols, np.float64) - self.camera_matrix[0, 2]) / self.config.px_per_mm

    def pair(self, image1, image2, shift_px: float, *, find_marks: bool = True,
             full_dn: int | None | str = "dtype") -> ph.PairResult:
        """As ``photometric.Reconstructor.pair``, on the flat-fielded frames (highlights from the raw ones)."""
        img1 = self.check_frame(image1, "image1")
        img2 = self.check_frame(image2, "image2")
        self._check_shift(shift_px)
        if isinstance(full_dn, str):
            full_dn = full_scale_dn(img1)
        mask, rep, sat = self._highlights(img1, img2, shift_px, full_dn)
        if not rep.usable:
            first, count = overlap(self.shape[1], shift_px)
            raise HighlightError(rep.problem(f"pair with D = {shift_px:.2f} px, columns {first}-"
                                                f"{first + count - 1} of image 1"))
        j1, j2 = self.flat_fielded(img1, 0), self.flat_fielded(img2, 1)
        if mask is None:
            res = self.pair_from_profiles(self.column_profile(j1), self.column_profile(j2), shift_px,
                                          find_marks=find_marks)
        else:
            res = self._pair_registered(*self.registered_masked(j1, j2, shift_px, mask), shift_px, find_marks)
        res.saturated_fraction = sat
        return res


def make_reconstructor(config: ph.PSConfig, shape, geometry: LightGeometry | None = None, flats=None, **kwargs):
    """The plain ``Reconstructor`` for collimated lights without flats, else a ``NearLightReconstructor``."""
    if (geometry is None or not geometry.near) and flats is None:
        return ph.Reconstructor(config, shape, **kwargs)
    geometry = geometry or LightGeometry(config.zenith_deg, tuple(config.azimuths_deg))
    return NearLightReconstructor(config, shape, geometry, flats, **kwargs)


def no_flats_warning(geometry: LightGeometry | None, has_flats: bool) -> str:
    """The WARN for near lights without flats ("" otherwise): what it costs."""
    if geometry is None or not geometry.near or has_flats:
        return ""
    r = min(math.sqrt(sum(c * c for c in p)) for p in geometry.positions_mm)
    return (f"near lights (from {r:.0f} mm) without flats: the irradiance across the field is modelled as bare "
            "point sources of equal strength (no LED fall-off, no unequal lights); what that misses bends the "
            "long-wave profile and with it the knives' relative depths (trough heights, run-out estimates); "
            "take flats (--flat1/--flat2, parameters flat1/flat2; docs/vision/flats.md)")
