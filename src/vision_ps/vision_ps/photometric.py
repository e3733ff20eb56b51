"""Dynamic photometric stereo reconstruction core (thesis chapter 4).

Pipeline for one photometric pair (frames lit from azimuths tau_1, tau_2 at zenith sigma):
undistort both frames (OpenCV; k1 only, eq. 4.12, or the full Brown model, eq. 4.11) ->
column-wise averages (eq. 4.8) -> register frame 2 by the encoder displacement (eq. 4.14-4.15)
-> gradient p(x) (eq. 4.7) -> height by Frankot-Chellappa integration (section 4.2.4) -> form
removal -> cuttermarks, absolute scale from the knife radius (``marks``), eq. 8.2, R_max.
Also: shape-from-shading gradient (eq. 4.10), three-image composite albedo (eq. 4.4) and its
scaled spread (section 4.5), correlation (eq. 4.13), correlation against mismatch
(Figures 4.14-4.15); stitching and measuring whole profiles are in ``profiles``, the configuration
in ``ps_config`` (both re-exported here).

Conventions: image columns run along the feed direction x, rows across it; azimuth from +x
(towards higher column index); the workpiece moves towards higher column index, so column j of
image 1 is column j + D of image 2.  Profile x is measured from image 1's column 0.

Distortion: Appendix A's k1 = -0.11749 comes from the Caltech toolbox, i.e. it applies to
normalised image coordinates ((u - c) / f), as OpenCV's does; eq. 4.12 written in pixels would
displace a corner pixel by ~10^4 px.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from . import marks as marks_mod
from .albedo import scaled_sd
from .integration import detrend, frankot_chellappa_1d
from .lighting import light_matrix
from .profiles import ProfileMeasurement, ProfileStitcher, detrended_marks, measure_profile, normalise
from .ps_config import APPENDIX_A_FOCAL_PX, APPENDIX_A_K1, PSConfig, PSError
from .registration import overlap, shift_image, shift_profile

__all__ = ["PSConfig", "PairResult", "Reconstructor", "reconstruct_pair", "undistort",
           "column_average", "ps_gradient", "sfs_gradient", "composite_albedo",
           "scaled_albedo_sd", "correlation", "profile_from_gradient", "mismatch_curve",
           "ProfileStitcher", "normalise", "default_camera_matrix", "PSError",
           "ProfileMeasurement", "measure_profile", "detrended_marks", "APPENDIX_A_FOCAL_PX", "APPENDIX_A_K1"]

BANDS_MAX_ROW_SHIFT_PX = 4.0  # "auto": beyond this the band approximation loses accuracy
BAND_TOLERANCE_PX = 0.05


def default_camera_matrix(width_px: int, height_px: int, focal_px=APPENDIX_A_FOCAL_PX,
                          principal_px=None) -> np.ndarray:
    """Appendix A's focal length, principal point at the sensor centre (as Appendix A's)."""
    cx, cy = principal_px if principal_px is not None else ((width_px - 1) / 2.0, (height_px - 1) / 2.0)
    return np.array([[focal_px[0], 0.0, cx], [0.0, focal_px[1], cy], [0.0, 0.0, 1.0]])


def undistort(image, camera_matrix, dist_coeffs) -> np.ndarray:
    """Correct lens distortion with OpenCV (cv2.undistort).

    ``dist_coeffs`` a single k1 (eq. 4.12) or OpenCV's (k1, k2, p1, p2, k3) (eq. 4.11).
    """
    d = np.atleast_1d(np.asarray(dist_coeffs, np.float64))
    if d.size == 1:
        d = np.array([d[0], 0.0, 0.0, 0.0, 0.0])  # eq. 4.12: k1 only
    return cv2.undistort(np.asarray(image), np.asarray(camera_matrix, np.float64), d)


def column_average(image, weights=None) -> np.ndarray:
    """I(j) = sum_i I(i, j) / m (eq. 4.8); with ``weights`` the weighted mean per column."""
    img = np.asarray(image)
    if weights is None:
        return cv2.reduce(img, 0, cv2.REDUCE_AVG, dtype=cv2.CV_64F).ravel()
    s = cv2.reduce(img.astype(np.float32), 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
    return s / weights


def ps_gradient(i1, i2, zenith_deg: float = 80.0, azimuth1_deg: float = 0.0,
                azimuth2_deg: float = 180.0) -> np.ndarray:
    """p = (I2 - I1) / (I2 cos t1 - I1 cos t2) / tan s (eq. 4.7)."""
    i1 = np.asarray(i1, np.float64)
    i2 = np.asarray(i2, np.float64)
    c1, c2 = math.cos(math.radians(azimuth1_deg)), math.cos(math.radians(azimuth2_deg))
    if abs(c1 - c2) < 1e-6:
        raise PSError(f"azimuths: got {azimuth1_deg:g} and {azimuth2_deg:g} deg; eq. 4.7 needs "
                      "cos(t1) != cos(t2) (lights on opposite sides across the marks)")
    den = i2 * c1 - i1 * c2
    with np.errstate(divide="ignore", invalid="ignore"):
        p = (i2 - i1) / den / math.tan(math.radians(zenith_deg))  # eq. 4.7
    return np.where(np.isfinite(p), p, 0.0)


def sfs_gradient(intensity, zenith_deg: float = 80.0, azimuth_deg: float = 0.0,
                 normalise_mean: bool = True) -> np.ndarray:
    """p = (cos s - I) / (cos t sin s) (eq. 4.10), one image.

    Eq. 4.9 assumes I_o rho = 1; with ``normalise_mean`` the profile is divided by its mean
    over cos s first (the mean slope of a planed surface is ~0), which is that assumption.
    """
    i = np.asarray(intensity, np.float64)
    s, t = math.radians(zenith_deg), math.radians(azimuth_deg)
    if abs(math.cos(t)) < 1e-6:
        raise PSError(f"azimuth: got {azimuth_deg:g} deg; eq. 4.10 needs cos(tau) != 0")
    if normalise_mean:
        i = i * (math.cos(s) / i.mean())
    return (math.cos(s) - i) / (math.cos(t) * math.sin(s))  # eq. 4.10


def composite_albedo(images, zenith_deg: float = 80.0, azimuths_deg=(0.0, 150.0, 180.0)) -> np.ndarray:
    """eta = rho I_o = |[s]^-1 I| per pixel (eq. 4.4) from three registered images."""
    if len(images) != 3:
        raise PSError(f"composite albedo: got {len(images)} images; expected 3 (eq. 4.4)")
    s = light_matrix(zenith_deg, azimuths_deg)
    if abs(np.linalg.det(s)) < 1e-9:
        raise PSError(f"azimuths {tuple(azimuths_deg)}: the light matrix is singular "
                      "(the three lights must not be coplanar with the surface point)")
    m = np.linalg.inv(s).astype(np.float32)
    stack = [np.asarray(im, np.float32) for im in images]
    acc = np.zeros_like(stack[0])
    for r in range(3):
        comp = m[r, 0] * stack[0] + m[r, 1] * stack[1] + m[r, 2] * stack[2]
        acc += comp * comp
    return np.sqrt(acc)  # eq. 4.4


def scaled_albedo_sd(eta) -> float:
    """Section 4.5: SD of the composite albedo divided by its maximum (MATLAB std2)."""
    return scaled_sd(eta)


def correlation(a, b) -> float:
    """corr2 (eq. 4.13): sum (A - mean A)(B - mean B) / sqrt(sum (A - mean A)^2 sum (B - mean B)^2)."""
    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    if a.shape != b.shape:
        raise PSError(f"correlation: got {a.size} and {b.size} values; expected equal lengths")
    da, db = a - a.mean(), b - b.mean()
    den = math.sqrt(float(np.dot(da, da)) * float(np.dot(db, db)))
    return float(np.dot(da, db) / den) if den > 0 else float("nan")


def profile_from_gradient(p, dx_mm: float, detrend_order: int = 1) -> np.ndarray:
    """Height [um] from the gradient: Frankot-Chellappa (section 4.2.4) and form removal."""
    return detrend(frankot_chellappa_1d(p, dx_mm) * 1e3, detrend_order)


@dataclass
class PairResult:
    """A reconstructed pair.  ``height`` is um above the deepest point, or [-1, 1]."""

    x_mm: np.ndarray  # from image 1's column 0
    height: np.ndarray
    height_units: str  # "um" or "normalised"
    height_ps_um: np.ndarray  # eq. 4.7 + FC heights at the nominal (ideal Lambertian) scale
    gradient: np.ndarray
    marks: marks_mod.MeasuredMarks  # heights in height_units
    scale: float | None  # um per nominal-PS um (curvature fit), None if normalised
    scale_spread: float | None
    shift_px: float
    first_column: int
    width_sd_mm: float
    rmax: float  # in height_units
    intensity1: np.ndarray = field(repr=False)
    intensity2: np.ndarray = field(repr=False)

    @property
    def rmax_um(self) -> float | None:
        return self.rmax if self.height_units == "um" else None


class Reconstructor:
    """Pair reconstruction with the undistortion maps prepared once for a frame size."""

    def __init__(self, config: PSConfig, shape: tuple[int, int]):
        self.config = config.validate()
        rows, cols = int(shape[0]), int(shape[1])
        if rows < 2 or cols < 16:
            raise PSError(f"frame shape: got {shape}; expected at least 2 x 16 pixels")
        self.shape = (rows, cols)
        self.camera_matrix = default_camera_matrix(cols, rows, config.focal_px, config.principal_px)
        d = config.dist_vector()
        self._identity = not np.any(d)
        self.mode = "none"
        if self._identity:
            return
        # OpenCV's undistortion maps (eq. 4.11/4.12): source pixel of every corrected pixel.
        m1, m2 = cv2.initUndistortRectifyMap(self.camera_matrix, d, None, self.camera_matrix,
                                             (cols, rows), cv2.CV_32FC1)
        self._map1, self._map2 = cv2.convertMaps(m1, m2, cv2.CV_16SC2)  # fixed point: fast remap
        ones = np.ones((rows, cols), np.float32)
        valid = cv2.remap(ones, self._map1, self._map2, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        self._weights = cv2.reduce(valid, 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
        if np.any(self._weights <= 0.5):
            raise PSError("undistortion leaves a column without valid pixels; "
                          "check focal_px and dist_coeffs")
        # Fast path: only column averages (eq. 4.8) are needed, and averaging is linear.  Sum
        # the raw frame over bands of rows, then resample each band's sums along x with the
        # band's mean source-x map; rows keep their band (the y map moves them < 3 px).
        row_shift = float(np.max(np.abs(m2 - np.arange(rows, dtype=np.float32)[:, None])))
        self.mode = config.undistort_mode
        if self.mode == "auto":
            self.mode = "bands" if row_shift <= BANDS_MAX_ROW_SHIFT_PX else "remap"
        hb = config.band_rows
        while True:
            self._bands = [(r0, min(r0 + hb, rows)) for r0 in range(0, rows, hb)]
            bx = np.stack([m1[r0:r1].mean(axis=0) for r0, r1 in self._bands]).astype(np.float32)
            dev = max(float(np.max(np.abs(m1[r0:r1] - bx[b])))
                      for b, (r0, r1) in enumerate(self._bands))
            if dev <= BAND_TOLERANCE_PX or hb == 1:
                break
            hb = max(1, hb // 2)
        self._band_mapx = bx
        self._band_mapy = np.repeat(np.arange(len(self._bands), dtype=np.float32)[:, None],
                                    cols, axis=1)
        bw = np.stack([valid[r0:r1].sum(axis=0) / (r1 - r0) for r0, r1 in self._bands])
        self._band_valid = bw.astype(np.float32)  # fraction of valid rows per band and column

    # ---- per frame --------------------------------------------------------------------------
    def check_frame(self, image, name: str = "image") -> np.ndarray:
        img = np.asarray(image)
        if img.ndim != 2:
            raise PSError(f"{name}: got shape {img.shape}; expected a single-channel 2-D image")
        if img.shape != self.shape:
            raise PSError(f"{name}: got {img.shape[1]} x {img.shape[0]} px; expected "
                          f"{self.shape[1]} x {self.shape[0]} px (same size as image 1)")
        if img.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
            raise PSError(f"{name}: got dtype {img.dtype}; expected uint8, uint16 or float")
        return img

    def undistorted(self, image) -> np.ndarray:
        img = self.check_frame(image)
        if self._identity:
            return img
        return cv2.remap(img, self._map1, self._map2, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def column_profile(self, image) -> np.ndarray:
        """Undistorted (eq. 4.11/4.12), then column-averaged (eq. 4.8) intensity profile."""
        img = self.check_frame(image)
        if self._identity:
            return column_average(img)
        if self.mode == "remap":
            und = cv2.remap(img, self._map1, self._map2, cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            s = cv2.reduce(und, 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
            return s / self._weights
        acc = cv2.CV_64F if img.dtype == np.float64 else cv2.CV_32F  # exact for 8/16-bit sums
        sums = np.vstack([cv2.reduce(img[r0:r1], 0, cv2.REDUCE_SUM, dtype=acc)
                          for r0, r1 in self._bands]).astype(np.float32)
        moved = cv2.remap(sums, self._band_mapx, self._band_mapy, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
        s = (moved * self._band_valid).sum(axis=0, dtype=np.float64)
        return s / self._weights

    # ---- per pair ---------------------------------------------------------------------------
    def gradient_from_profiles(self, prof1, prof2, shift_px: float):
        """Register profile 2 by D (eq. 4.14-4.15) and apply eq. 4.7 on the overlap."""
        cfg = self.config
        cols = self.shape[1]
        if not math.isfinite(shift_px) or abs(shift_px) > cols - 16:
            raise PSError(f"shift: got {shift_px:g} px; expected |D| <= {cols - 16} px so that "
                          f"the {cols}-px frames overlap by at least 16 columns")
        first, count = overlap(cols, shift_px)
        i1 = np.asarray(prof1, np.float64)[first:first + count]
        i2 = shift_profile(prof2, shift_px, first, count)
        p = ps_gradient(i1, i2, cfg.zenith_deg, cfg.azimuths_deg[0], cfg.azimuths_deg[1])
        return first, i1, i2, p

    def pair(self, image1, image2, shift_px: float, *, find_marks: bool = True) -> PairResult:
        """Profile and cuttermarks from a photometric pair whose image 2 is shifted by D px."""
        self.check_frame(image1, "image1")
        self.check_frame(image2, "image2")
        prof1 = self.column_profile(image1)
        prof2 = self.column_profile(image2)
        return self.pair_from_profiles(prof1, prof2, shift_px, find_marks=find_marks)

    def pair_from_profiles(self, prof1, prof2, shift_px: float, *,
                           find_marks: bool = True) -> PairResult:
        cfg = self.config
        first, i1, i2, p = self.gradient_from_profiles(prof1, prof2, shift_px)
        dx = 1.0 / cfg.px_per_mm
        x = (first + np.arange(p.size)) * dx
        z = profile_from_gradient(p, dx, cfg.detrend_order)
        mk = (marks_mod.extract_marks(x, z, pitch_mm=cfg.pitch_mm) if find_marks
              else marks_mod.extract_marks(x[:0], z[:0]))
        scale = spread = None
        if cfg.radius_mm is not None and len(mk):
            s, sp = marks_mod.height_scale(mk, cfg.radius_mm, cfg.cut_feed_mm_s, cfg.rpm)
            if math.isfinite(s) and s > 0:
                scale, spread = s, sp
        if scale is not None:
            height = (z - z.min()) * scale
            units = "um"
            mk = mk.scaled(scale, float(z.min()))
        else:
            height = normalise(z)
            units = "normalised"
            rng = float(z.max() - z.min())
            mk = mk.scaled(2.0 / rng if rng > 0 else 0.0, float(z.min()), -1.0)
        sd = marks_mod.width_sd_mm(mk.width_mm, cfg.pitch_mm) if len(mk) else float("nan")
        return PairResult(x, height, units, z, p, mk, scale, spread, float(shift_px), first, sd,
                          marks_mod.rmax(height), i1, i2)

    # ---- three images -------------------------------------------------------------------------
    def albedo_sd(self, image1, image2, image3, shift2_px: float = 0.0, shift3_px: float = 0.0,
                  azimuths_deg=None) -> tuple[float, np.ndarray]:
        """Section 4.5 spread of the composite albedo (eq. 4.4) of three registered frames.

        Static frames (both shifts 0) are used as taken, as in section 4.5; moving ones are
        undistorted and registered by their encoder shifts on the common columns.
        """
        cfg = self.config
        az = tuple(azimuths_deg or cfg.azimuths_deg)
        if len(az) < 3:
            raise PSError(f"azimuths_deg: got {az}; expected three (image 1, 2, 3)")
        imgs = [self.check_frame(im, n) for im, n in ((image1, "image1"), (image2, "image2"),
                                                      (image3, "image3"))]
        if shift2_px == 0 and shift3_px == 0:
            eta = composite_albedo(imgs, cfg.zenith_deg, az[:3])
            return scaled_albedo_sd(eta), eta
        cols = self.shape[1]
        lo = max(0.0, -shift2_px, -shift3_px)
        hi = min(cols - 1.0, cols - 1.0 - shift2_px, cols - 1.0 - shift3_px)
        first, count = int(math.ceil(lo)), int(math.floor(hi)) - int(math.ceil(lo)) + 1
        if count < 16:
            raise PSError(f"shifts {shift2_px:g}, {shift3_px:g} px leave {max(count, 0)} common "
                          "columns; expected at least 16")
        und = [self.undistorted(im).astype(np.float32) for im in imgs]
        reg = [und[0][:, first:first + count],
               shift_image(und[1], shift2_px, first, count),
               shift_image(und[2], shift3_px, first, count)]
        eta = composite_albedo(reg, cfg.zenith_deg, az[:3])
        return scaled_albedo_sd(eta), eta

    def ps_sfs_correlation(self, image1, image2, shift_px: float = 0.0) -> float:
        """Correlation (eq. 4.13) of the PS profile with the SFS profile of image 1 (Table 4.1)."""
        cfg = self.config
        prof1, prof2 = self.column_profile(image1), self.column_profile(image2)
        first, i1, _, p = self.gradient_from_profiles(prof1, prof2, shift_px)
        dx = 1.0 / cfg.px_per_mm
        ps = profile_from_gradient(p, dx, cfg.detrend_order)
        sfs = profile_from_gradient(sfs_gradient(i1, cfg.zenith_deg, cfg.azimuths_deg[0]), dx,
                                    cfg.detrend_order)
        return correlation(ps, sfs)


def reconstruct_pair(image1, image2, shift_px: float, config: PSConfig) -> PairResult:
    """One-off pair reconstruction (builds the undistortion maps every call)."""
    img = np.asarray(image1)
    if img.ndim != 2:
        raise PSError(f"image1: got shape {img.shape}; expected a single-channel 2-D image")
    return Reconstructor(config, img.shape).pair(image1, image2, shift_px)


def mismatch_curve(prof1, prof2, shift_px: float, mismatches_px,
                   config: PSConfig) -> list[tuple[float, float]]:
    """Correlation (eq. 4.13) of the matched profile with profiles mismatched by m px
    (Figures 4.14-4.15): image 2 registered with D + m instead of D, both profiles computed
    on the columns they share."""
    cfg = config.validate()
    cols = np.asarray(prof1).size
    dx = 1.0 / cfg.px_per_mm
    out = []
    for m in mismatches_px:
        d_bad = shift_px + float(m)
        f0, n0 = overlap(cols, shift_px)
        f1, n1 = overlap(cols, d_bad)
        first, last = max(f0, f1), min(f0 + n0, f1 + n1)
        if last - first < 16:
            out.append((float(m), float("nan")))
            continue
        i1 = np.asarray(prof1, np.float64)[first:last]
        good = ps_gradient(i1, shift_profile(prof2, shift_px, first, last - first),
                           cfg.zenith_deg, cfg.azimuths_deg[0], cfg.azimuths_deg[1])
        bad = ps_gradient(i1, shift_profile(prof2, d_bad, first, last - first),
                          cfg.zenith_deg, cfg.azimuths_deg[0], cfg.azimuths_deg[1])
        out.append((float(m), correlation(profile_from_gradient(good, dx, cfg.detrend_order),
                                          profile_from_gradient(bad, dx, cfg.detrend_order))))
    return out
