"""Specular highlights left out of a photometric pair's column averages (thesis eq. 4.1, 4.7, 4.8).

Lambert's law (eq. 4.1) does not hold where a specular highlight added light, so when a pair has pixels
at full scale its highlights are left out of the column averages (eq. 4.8): the full-scale pixels of
both frames (each shifted by D onto image 1, ``shift_mask``), dilated by ``HIGHLIGHT_DILATE_PX``
(``saturation_mask``), and the pixels whose light ratio I1/I2 is off their column's median
(``ratio_outliers``: the unclipped part).  The planed surface is a cylinder along the knife axis
(section 4.2.2, q = 0): every row of a column sees the same p(x), so the kept rows of a column measure
it.  A column keeping fewer than ``MIN_VALID_ROWS_FRACTION`` of its rows is untrusted: its gradient is
interpolated linearly along x from its neighbours (``fill_along_x``), exact inside one mark (a circular
arc has p linear in x); it only moves a cusp that falls in the gap.  A pair is refused
(``HighlightError``) when more than ``MAX_UNTRUSTED_COLUMN_FRACTION`` of its columns are untrusted or the
highlights cover more than ``MAX_MASKED_FRACTION`` of it; a frame alone by the same limits on its own
full-scale pixels (``saturation_report``).  The reconstruction applies them (``photometric``).
Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .ps_config import PSError
from .registration import overlap, shift_image

__all__ = ["HighlightError", "SaturationReport", "saturation_report", "mask_report", "saturation_mask",
           "ratio_outliers", "full_scale_dn", "fill_along_x", "dilate_mask", "shift_mask", "HIGHLIGHT_DILATE_PX",
           "HIGHLIGHT_OUTLIER_SD", "MIN_VALID_ROWS_FRACTION", "MAX_UNTRUSTED_COLUMN_FRACTION", "MAX_MASKED_FRACTION"]


class HighlightError(PSError):
    """A pair or frame with too much of it in highlights to measure (``SaturationReport``)."""


# 2 px: the rim of the clipped core (point spread, motion blur,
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


def full_scale_dn(image, bits: int | None = None) -> int | None:
    """The value a clipped pixel holds: 2^bits - 1 (default the dtype's), None for float images."""
    dt = np.asarray(image).dtype
    if dt == np.uint8:
        return 255
    if dt == np.uint16:
        return (1 << int(bits)) - 1 if bits else 65535
    return None


def dilate_mask(mask, dilate_px: int):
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
    return dilate_mask(sat, dilate_px)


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


def shift_mask(mask, shift_px: float) -> np.ndarray:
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
