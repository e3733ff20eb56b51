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

Highlights: Lambert's law (eq. 4.1) does not hold where a specular highlight added light, so when
a pair has pixels at full scale its highlights are left out of the column averages (eq. 4.8): the
full-scale pixels of both frames (each shifted by D onto image 1), dilated by
``HIGHLIGHT_DILATE_PX``, and the pixels whose light ratio I1/I2 is off their column's median
(``ratio_outliers``: the unclipped part).  The planed surface is a cylinder along the knife axis
(section 4.2.2, q = 0): every row of a column sees the same p(x), so the kept rows of the same
column measure it; both frames are averaged over the same rows (``registered_masked``) so that the
albedo still cancels in eq. 4.7.  A column keeping fewer than ``MIN_VALID_ROWS_FRACTION`` of its rows
is untrusted: its gradient is interpolated linearly along x from its neighbours, which is exact
inside one mark (a circular arc has p linear in x) and only moves a cusp that falls in the gap.
A pair is refused (``HighlightError``) when more than ``MAX_UNTRUSTED_COLUMN_FRACTION`` of its
columns are untrusted or the highlights cover more than ``MAX_MASKED_FRACTION`` of it; a frame
alone by the same limits on its own full-scale pixels (``saturation_report``).

Conventions: image columns run along the feed direction x, rows across it; azimuth from +x
(towards higher column index); the workpiece moves towards higher column index, so column j of
image 1 is column j + D of image 2.  Profile x is measured from image 1's column 0.

Distortion: Appendix A's k1 = -0.11749 comes from the Caltech toolbox, i.e. it applies to
normalised image coordinates ((u - c) / f), as OpenCV's does; eq. 4.12 written in pixels would
displace a corner pixel by ~10^4 px.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import dataclasses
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
           "ProfileMeasurement", "measure_profile", "detrended_marks", "APPENDIX_A_FOCAL_PX", "APPENDIX_A_K1",
           "SaturationReport", "saturation_report", "mask_report", "HighlightError", "saturation_mask",
           "ratio_outliers", "full_scale_dn", "fill_along_x", "HIGHLIGHT_DILATE_PX", "HIGHLIGHT_OUTLIER_SD",
           "MIN_VALID_ROWS_FRACTION", "MAX_UNTRUSTED_COLUMN_FRACTION", "MAX_MASKED_FRACTION"]

class HighlightError(PSError):
    """A pair or frame with too much of it in highlights to measure (``SaturationReport``)."""


BANDS_MAX_ROW_SHIFT_PX = 4.0  # "auto": beyond this the band approximation loses accuracy
BAND_TOLERANCE_PX = 0.05
# Highlights (module docstring).  2 px: the rim of the clipped core (point spread, motion blur,
# the unclipped edge of the highlight) and the ~1 px the join moves the mask between the frames
# under distortion (it shifts by D in raw pixels; eq. 4.12 changes D by < 0.01 D px at the corners).
HIGHLIGHT_DILATE_PX = 2
# 3 robust SDs of the pixel light ratio: noise alone leaves out ~0.3 % of the pixels (harmless: both
# frames lose the same points), a highlight adding a tenth of the Lambertian level is caught.
HIGHLIGHT_OUTLIER_SD = 3.0
# A quarter of the rows: the column mean's noise is then at most twice the full column's (64 rows of
# a 256-row frame still average the albedo texture along the knife axis).
MIN_VALID_ROWS_FRACTION = 0.25
RATIO_MEDIAN_ROWS = 64
# 2 % of the columns (26 of 1292, half a 2 mm mark at 24.85 px/mm): the gradient filled over a run of
# untrusted columns is exact inside a mark, but a run over a cusp moves it by up to half the run and
# leaves a height step (the integral over the run is unknown), so beyond about half a mark of filled
# columns the profile and the mark widths (eq. 8.2) are interpolated rather than measured.
MAX_UNTRUSTED_COLUMN_FRACTION = 0.02
# Half the pair's pixels: the ratio test misses the highlights' light below 3 SDs, and once the
# highlights cover most of every column that light is no longer small against the Lambertian
# signal (simulated glossy facets, ``highlights``: correlation >= 0.98 up to 45 % masked (8 %
# clipped), 0.96 at 51 % (10 %), < 0.9 at 57 % (12 %)).
MAX_MASKED_FRACTION = 0.5


def default_camera_matrix(width_px: int, height_px: int, focal_px=APPENDIX_A_FOCAL_PX,
                          principal_px=None) -> np.ndarray:
    """Appendix A's focal length, principal point at the sensor centre (as Appendix A's)."""
    cx, cy = principal_px if principal_px is not None else ((width_px - 1) / 2.0, (height_px - 1) / 2.0)
    return np.array([[focal_px[0], 0.0, cx], [0.0, focal_px[1], cy], [0.0, 0.0, 1.0]])


def full_scale_dn(image, bits: int | None = None) -> int | None:
    """The value a clipped pixel holds: 2^bits - 1 (default the dtype's), None for float images."""
    dt = np.asarray(image).dtype
    if dt == np.uint8:
        return 255
    if dt == np.uint16:
        return (1 << int(bits)) - 1 if bits else 65535
    return None


def _dilate(mask, dilate_px: int):
    if dilate_px <= 0:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
    return cv2.dilate(mask.view(np.uint8), k).astype(bool)


def saturation_mask(image, full_dn: int | None, dilate_px: int = HIGHLIGHT_DILATE_PX):
    """Pixels at full scale dilated by ``dilate_px`` (a disc); None when nothing is clipped."""
    if full_dn is None:
        return None
    sat = np.asarray(image) >= full_dn
    if not sat.any():
        return None
    return _dilate(sat, dilate_px)


def ratio_outliers(image1, image2, shift_px: float, outlier_sd: float = HIGHLIGHT_OUTLIER_SD) -> np.ndarray:
    """Pixels of image 1 whose ratio to the registered image 2 departs from their column's median
    ratio by more than ``outlier_sd`` robust SDs (True = a highlight in either frame).

    Lambert (eq. 4.1) on a cylinder along the knife axis (q = 0): I1/I2 = s1(p)/s2(p) is the same
    for every row of a column and the albedo cancels, so a pixel off its column's ratio carries
    light that one of the lights put there alone: a highlight, clipped or not.  Image 2 is shifted
    by D in raw pixels (eq. 4.14-4.15; distortion changes D by < 0.01 D px)."""
    i1 = np.asarray(image1, np.float32)
    rows, cols = i1.shape
    first, count = overlap(cols, shift_px)
    out = np.zeros((rows, cols), bool)
    if count < 1:
        return out
    i2 = shift_image(np.asarray(image2, np.float32), shift_px, first, count)
    lr = np.log(i1[:, first:first + count] + 1.0) - np.log(i2 + 1.0)
    # Medians from at most ~64 evenly spaced rows: within 0.2 robust SDs, a tenth of the time.
    sub = slice(None, None, max(1, rows // RATIO_MEDIAN_ROWS))
    e = lr - np.median(lr[sub], axis=0)
    sd = 1.4826 * float(np.median(np.abs(e[sub])))
    out[:, first:first + count] = np.abs(e) > outlier_sd * max(sd, 1e-6)
    return out


@dataclass(frozen=True)
class SaturationReport:
    """How much of a frame (or a pair's joint mask) is clipped, left out and untrusted (eq. 4.8)."""

    full_dn: int | None
    saturated_fraction: float      # pixels at full scale
    masked_fraction: float         # left out: dilated full-scale pixels (a pair: and ratio outliers)
    untrusted_columns: int         # fewer than MIN_VALID_ROWS_FRACTION of their rows kept
    columns: int
    longest_run: tuple[int, int]   # (first column, count) of the longest run of untrusted columns
    max_untrusted_column_fraction: float = MAX_UNTRUSTED_COLUMN_FRACTION
    max_masked_fraction: float = MAX_MASKED_FRACTION

    @property
    def untrusted_column_fraction(self) -> float:
        return self.untrusted_columns / self.columns if self.columns else 0.0

    @property
    def usable(self) -> bool:
        return (self.untrusted_column_fraction <= self.max_untrusted_column_fraction
                and self.masked_fraction <= self.max_masked_fraction)

    def problem(self, where: str) -> str:
        """One line (what, where, expected) when not usable, else ""."""
        if self.usable:
            return ""
        fix = "(shorter exposure, less gain or a polariser: eq. 4.7 needs Lambertian intensities)"
        sat = f"{100 * self.saturated_fraction:.1f} % of the pixels at full scale {self.full_dn}"
        if self.masked_fraction > self.max_masked_fraction:
            return (f"{where}: highlights cover {100 * self.masked_fraction:.1f} % of the pixels ({sat}); "
                    f"expected at most {100 * self.max_masked_fraction:g} % {fix}")
        first, n = self.longest_run
        return (f"{where}: {100 * self.untrusted_column_fraction:.1f} % of the columns keep fewer than "
                f"{100 * MIN_VALID_ROWS_FRACTION:g} % of their rows out of the highlights (longest run columns "
                f"{first}-{first + n - 1}; {sat}); expected at most "
                f"{100 * self.max_untrusted_column_fraction:g} % {fix}")


def mask_report(mask, full_dn: int | None, saturated_fraction: float,
                min_valid_rows_fraction: float = MIN_VALID_ROWS_FRACTION, **limits) -> SaturationReport:
    """``SaturationReport`` of a highlight mask (True = left out); ``limits``: the thresholds."""
    if mask is None:   # nothing left out
        return SaturationReport(full_dn, saturated_fraction, 0.0, 0, 0, (0, 0), **limits)
    rows, cols = mask.shape
    bad = (rows - np.count_nonzero(mask, axis=0)) < min_valid_rows_fraction * rows
    run = (0, 0)
    if bad.any():
        edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.view(np.int8), [0]))))
        starts, ends = edges[::2], edges[1::2]
        k = int(np.argmax(ends - starts))
        run = (int(starts[k]), int(ends[k] - starts[k]))
    return SaturationReport(full_dn, saturated_fraction, float(mask.mean()), int(bad.sum()), cols, run, **limits)


def saturation_report(image, full_dn: int | None, dilate_px: int = HIGHLIGHT_DILATE_PX,
                      min_valid_rows_fraction: float = MIN_VALID_ROWS_FRACTION, **limits) -> SaturationReport:
    """A frame on its own: its full-scale pixels, dilated, and the columns they leave untrusted
    (a pair adds the ratio outliers of the two frames, ``Reconstructor.pair``)."""
    img = np.asarray(image)
    if full_dn is None or not img.size:
        return SaturationReport(full_dn, 0.0, 0.0, 0, img.shape[-1] if img.ndim else 0, (0, 0), **limits)
    sat_frac = float(np.count_nonzero(img >= full_dn)) / img.size
    mask = saturation_mask(img, full_dn, dilate_px) if sat_frac else None
    rep = mask_report(mask, full_dn, sat_frac, min_valid_rows_fraction, **limits)
    return rep if mask is not None else dataclasses.replace(rep, columns=img.shape[-1])


def _shift_mask(mask, shift_px: float) -> np.ndarray:
    """out[:, j] = mask[:, j - D] for both integer neighbours of a fractional D (OR)."""
    out = np.zeros_like(mask)
    cols = mask.shape[1]
    for s in {int(math.floor(shift_px)), int(math.ceil(shift_px))}:
        if abs(s) >= cols:
            continue
        if s >= 0:
            out[:, s:] |= mask[:, :cols - s]
        else:
            out[:, :cols + s] |= mask[:, -s:]
    return out


def fill_along_x(values, bad) -> np.ndarray:
    """``values`` with the ``bad`` samples interpolated linearly from their good neighbours
    (held at the ends)."""
    v = np.asarray(values, np.float64).copy()
    bad = np.asarray(bad, bool)
    if bad.any():
        idx = np.arange(v.size)
        v[bad] = np.interp(idx[bad], idx[~bad], v[~bad])
    return v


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
    marks: marks_mod.CutterMarks  # heights in height_units (heights_normalised if not um)
    scale: float | None  # um per nominal-PS um (curvature fit), None if normalised
    scale_spread: float | None
    shift_px: float
    first_column: int
    width_sd_mm: float
    rmax: float  # in height_units
    intensity1: np.ndarray = field(repr=False)
    intensity2: np.ndarray = field(repr=False)
    saturated_fraction: tuple[float, float] = (0.0, 0.0)  # pixels at full scale in image 1, 2
    filled_fraction: float = 0.0  # profile samples interpolated along x (untrusted columns)

    @property
    def rmax_um(self) -> float | None:
        return self.rmax if self.height_units == "um" else None


class Reconstructor:
    """Pair reconstruction with the undistortion maps prepared once for a frame size.

    ``dilate_px``, ``min_valid_rows_fraction``, ``outlier_sd``: the highlight mask, and
    ``max_untrusted_column_fraction``, ``max_masked_fraction``: when a pair is refused (module
    docstring and the constants)."""

    def __init__(self, config: PSConfig, shape: tuple[int, int], *, dilate_px: int = HIGHLIGHT_DILATE_PX,
                 min_valid_rows_fraction: float = MIN_VALID_ROWS_FRACTION,
                 outlier_sd: float = HIGHLIGHT_OUTLIER_SD,
                 max_untrusted_column_fraction: float = MAX_UNTRUSTED_COLUMN_FRACTION,
                 max_masked_fraction: float = MAX_MASKED_FRACTION):
        self.config = config.validate()
        if not (isinstance(dilate_px, (int, np.integer)) and 0 <= dilate_px <= 32):
            raise PSError(f"dilate_px: got {dilate_px!r}; expected an integer 0..32")
        if not 0 < min_valid_rows_fraction <= 1:
            raise PSError(f"min_valid_rows_fraction: got {min_valid_rows_fraction!r}; expected 0 < f <= 1")
        if not (math.isfinite(outlier_sd) and outlier_sd > 0):
            raise PSError(f"outlier_sd: got {outlier_sd!r}; expected a finite value > 0")
        for name, v in (("max_untrusted_column_fraction", max_untrusted_column_fraction),
                        ("max_masked_fraction", max_masked_fraction)):
            if not 0 <= v <= 1:
                raise PSError(f"{name}: got {v!r}; expected 0..1")
        self.max_untrusted_column_fraction = float(max_untrusted_column_fraction)
        self.max_masked_fraction = float(max_masked_fraction)
        self.dilate_px = int(dilate_px)
        self.outlier_sd = float(outlier_sd)
        self.min_valid_rows_fraction = float(min_valid_rows_fraction)
        rows, cols = int(shape[0]), int(shape[1])
        if rows < 2 or cols < 16:
            raise PSError(f"frame shape: got {shape}; expected at least 2 x 16 pixels")
        self.shape = (rows, cols)
        self._weights = np.full(cols, float(rows))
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

    def column_profile(self, image, mask=None) -> np.ndarray:
        """Undistorted (eq. 4.11/4.12), then column-averaged (eq. 4.8) intensity profile.

        ``mask`` (True = left out, raw pixel coordinates): the mean of the other pixels of each
        column; NaN where fewer than ``min_valid_rows_fraction`` of the rows remain."""
        img = self.check_frame(image)
        if mask is not None:
            return self._masked_column_profile(img, mask)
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

    def _masked_column_profile(self, img, mask) -> np.ndarray:
        mask = np.asarray(mask, bool)
        if mask.shape != self.shape:
            raise PSError(f"mask: got shape {mask.shape}; expected {self.shape} like the frame")
        keep = (~mask).astype(np.float32)
        kept = img.astype(np.float32) * keep  # exact for 8- to 16-bit data
        if self._identity:
            s = cv2.reduce(kept, 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
            w = cv2.reduce(keep, 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
        elif self.mode == "remap":
            rm = lambda a: cv2.remap(a, self._map1, self._map2, cv2.INTER_LINEAR,  # noqa: E731
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            s = cv2.reduce(rm(kept), 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
            w = cv2.reduce(rm(keep), 0, cv2.REDUCE_SUM, dtype=cv2.CV_64F).ravel()
        else:  # the bands of column_profile, on the kept sums and the kept-pixel counts
            sums = np.vstack([cv2.reduce(kept[r0:r1], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32F)
                              for r0, r1 in self._bands])
            cnts = np.vstack([cv2.reduce(keep[r0:r1], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32F)
                              for r0, r1 in self._bands])
            mv = lambda a: cv2.remap(a, self._band_mapx, self._band_mapy, cv2.INTER_LINEAR,  # noqa: E731
                                     borderMode=cv2.BORDER_REPLICATE)
            s = (mv(sums) * self._band_valid).sum(axis=0, dtype=np.float64)
            w = (mv(cnts) * self._band_valid).sum(axis=0, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            prof = s / w
        prof[w < self.min_valid_rows_fraction * self._weights - 1e-6] = np.nan
        return prof

    def highlight_mask(self, image1, image2, shift_px: float, full_dn: int | None):
        """The pair's highlights in image 1's raw pixels (True = left out), None when neither
        frame has a pixel at full scale: image 1's full-scale pixels and image 2's shifted onto
        image 1 by D, dilated by ``dilate_px``, and the pixels off their column's light ratio
        (``ratio_outliers``: the unclipped part of the highlights)."""
        if full_dn is None:
            return None
        s1, s2 = np.asarray(image1) >= full_dn, np.asarray(image2) >= full_dn
        if not (s1.any() or s2.any()):
            return None
        joint = _dilate(s1 | _shift_mask(s2, -shift_px), self.dilate_px)
        return joint | ratio_outliers(image1, image2, shift_px, self.outlier_sd)

    def registered_masked(self, image1, image2, shift_px: float, mask):
        """(first, I1, I2 registered) on the common columns, both averaged over the same rows.

        Column j of image 1 keeps the rows ``mask`` keeps there; its partner j + D in image 2 is
        (1 - t) column k + t column k + 1 (k = j + floor D, eq. 4.14-4.15 as ``shift_profile``),
        and both of those are averaged over column j's rows too, so the two means cover the same
        surface points and the albedo cancels in eq. 4.7 (rows differing between the frames would
        not: a wood texture's mean over other points is another mean)."""
        self._check_shift(shift_px)
        cols = self.shape[1]
        first, count = overlap(cols, shift_px)
        f = int(math.floor(shift_px))
        t = float(shift_px) - f
        j = np.arange(first, first + count)
        i1 = self.column_profile(image1, mask)[first:first + count]
        a = self.column_profile(image2, _shift_mask(mask, f))[np.clip(j + f, 0, cols - 1)]
        if t == 0.0:
            return first, i1, a
        b = self.column_profile(image2, _shift_mask(mask, f + 1))[np.clip(j + f + 1, 0, cols - 1)]
        return first, i1, (1.0 - t) * a + t * b

    def mismatch_profiles(self, image1, image2, shift_px: float, full_dn: int | None):
        """Whole-frame column profiles for ``mismatch_curve``: the highlights masked (image 2 with
        the mask shifted by D) and untrusted columns filled along x."""
        self._check_shift(shift_px)
        mask = self.highlight_mask(image1, image2, shift_px, full_dn)
        if mask is None:
            return self.column_profile(image1), self.column_profile(image2)
        out = []
        for img, m in ((image1, mask), (image2, _shift_mask(mask, shift_px))):
            prof = self.column_profile(img, m)
            bad = ~np.isfinite(prof)
            out.append(fill_along_x(prof, bad) if bad.any() and not bad.all() else prof)
        return tuple(out)

    # ---- per pair ---------------------------------------------------------------------------
    def _check_shift(self, shift_px: float) -> None:
        cols = self.shape[1]
        if not math.isfinite(shift_px) or abs(shift_px) > cols - 16:
            raise PSError(f"shift: got {shift_px:g} px; expected |D| <= {cols - 16} px so that "
                          f"the {cols}-px frames overlap by at least 16 columns")

    def gradient_from_profiles(self, prof1, prof2, shift_px: float):
        """Register profile 2 by D (eq. 4.14-4.15) and apply eq. 4.7 on the overlap; NaN
        (untrusted) columns are filled along x."""
        first, i1, i2 = self._register(prof1, prof2, shift_px)
        return (first,) + self._gradient(i1, i2, first, shift_px)[:3]

    def _register(self, prof1, prof2, shift_px: float):
        self._check_shift(shift_px)
        first, count = overlap(self.shape[1], shift_px)
        return first, np.asarray(prof1, np.float64)[first:first + count], shift_profile(prof2, shift_px, first,
                                                                                         count)

    def eq_4_7(self, i1, i2, first: int, shift_px: float):  # near lights: near_light.NearLightReconstructor
        return ps_gradient(i1, i2, self.config.zenith_deg, self.config.azimuths_deg[0], self.config.azimuths_deg[1])

    def _gradient(self, i1, i2, first: int = 0, shift_px: float = 0.0):
        """(I1, I2, p, filled fraction): eq. 4.7 on profiles registered from image 1's column ``first``."""
        i1, i2 = np.asarray(i1, np.float64), np.asarray(i2, np.float64)
        bad = ~(np.isfinite(i1) & np.isfinite(i2))  # untrusted columns (NaN from the mask)
        if bad.any():
            if np.count_nonzero(~bad) < 16:
                raise PSError(f"highlights: {np.count_nonzero(~bad)} of the {bad.size} common columns keep "
                              f"{100 * self.min_valid_rows_fraction:g} % of their rows below full scale; "
                              "expected at least 16 (shorter exposure or less gain)")
            i1, i2 = fill_along_x(i1, bad), fill_along_x(i2, bad)
        p = self.eq_4_7(i1, i2, first, shift_px)
        if bad.any():
            p = fill_along_x(p, bad)  # linear in x inside a mark (module docstring)
        return i1, i2, p, float(bad.mean())

    def _highlights(self, img1, img2, shift_px: float, full_dn):
        mask = self.highlight_mask(img1, img2, shift_px, full_dn)
        sat = (0.0, 0.0) if full_dn is None else (float(np.count_nonzero(img1 >= full_dn)) / img1.size,
                                                  float(np.count_nonzero(img2 >= full_dn)) / img2.size)
        first, count = overlap(self.shape[1], shift_px)
        rep = mask_report(None if mask is None else mask[:, first:first + count], full_dn, max(sat),
                          self.min_valid_rows_fraction,
                          max_untrusted_column_fraction=self.max_untrusted_column_fraction,
                          max_masked_fraction=self.max_masked_fraction)
        return mask, rep, sat

    def highlight_report(self, image1, image2, shift_px: float, full_dn: int | None = None) -> SaturationReport:
        """The pair's ``SaturationReport`` on its common columns (what ``pair`` refuses by);
        ``full_dn`` None: the dtype's full scale."""
        img1, img2 = self.check_frame(image1, "image1"), self.check_frame(image2, "image2")
        self._check_shift(shift_px)
        return self._highlights(img1, img2, shift_px, full_scale_dn(img1) if full_dn is None else full_dn)[1]

    def pair(self, image1, image2, shift_px: float, *, find_marks: bool = True,
             full_dn: int | None | str = "dtype") -> PairResult:
        """Profile and cuttermarks from a photometric pair whose image 2 is shifted by D px.

        ``full_dn``: the clipped value (highlights are masked, module docstring); "dtype": the
        dtype's full scale (``full_scale_dn``), None: no masking."""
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
        if mask is None:
            res = self.pair_from_profiles(self.column_profile(img1), self.column_profile(img2), shift_px,
                                          find_marks=find_marks)
        else:
            res = self._pair_registered(*self.registered_masked(img1, img2, shift_px, mask), shift_px,
                                        find_marks)
        res.saturated_fraction = sat
        return res

    def pair_from_profiles(self, prof1, prof2, shift_px: float, *,
                           find_marks: bool = True) -> PairResult:
        return self._pair_registered(*self._register(prof1, prof2, shift_px), shift_px, find_marks)

    def _pair_registered(self, first: int, i1, i2, shift_px: float, find_marks: bool) -> PairResult:
        cfg = self.config
        i1, i2, p, filled = self._gradient(i1, i2, first, shift_px)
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
            mk = mk.rescaled_heights(scale, float(z.min()), normalised=False)
        else:
            height = normalise(z)
            units = "normalised"
            rng = float(z.max() - z.min())
            mk = mk.rescaled_heights(2.0 / rng if rng > 0 else 0.0, float(z.min()), -1.0, normalised=True)
        sd = marks_mod.width_sd_mm(mk.width_mm, cfg.pitch_mm) if len(mk) else float("nan")
        return PairResult(x, height, units, z, p, mk, scale, spread, float(shift_px), first, sd,
                          marks_mod.rmax(height), i1, i2, filled_fraction=filled)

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
