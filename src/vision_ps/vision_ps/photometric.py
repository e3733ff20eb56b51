"""Dynamic photometric stereo reconstruction of one pair (thesis chapter 4).

Pipeline for one photometric pair (frames lit from azimuths tau_1, tau_2 at zenith sigma):
undistort both frames and average their columns (eq. 4.11-4.12, 4.8; ``column_profiles``) ->
register frame 2 by the encoder displacement (eq. 4.14-4.15) -> gradient p(x) (eq. 4.7) -> height
by Frankot-Chellappa integration (section 4.2.4) -> form removal -> cuttermarks, absolute scale from
the knife radius (``marks``), eq. 8.2, R_max.  Also: the three-image composite albedo's scaled
spread (eq. 4.4, section 4.5), the PS-SFS correlation (eq. 4.10, 4.13, Table 4.1) and correlation
against mismatch (Figures 4.14-4.15).  The equations themselves are in ``ps_equations``; the
highlights left out of the column averages and when a pair is refused in ``saturation``; stitching
and measuring whole profiles in ``profiles``, the configuration in ``ps_config`` (these two
re-exported here).

Highlights: with pixels at full scale, both frames are averaged over the same rows
(``registered_masked``) so that the albedo still cancels in eq. 4.7; untrusted columns' gradients
are filled along x (``saturation``).

Conventions: image columns run along the feed direction x, rows across it; azimuth from +x
(towards higher column index); the workpiece moves towards higher column index, so column j of
image 1 is column j + D of image 2.  Profile x is measured from image 1's column 0.
Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import marks as marks_mod
from .column_profiles import ColumnProfiler
from .profiles import ProfileMeasurement, ProfileStitcher, detrended_marks, measure_profile, normalise
from .ps_config import APPENDIX_A_FOCAL_PX, APPENDIX_A_K1, PSConfig, PSError
from .ps_equations import composite_albedo, correlation, profile_from_gradient, ps_gradient, scaled_albedo_sd, \
    sfs_gradient
from .registration import overlap, shift_image, shift_profile
from .saturation import (HIGHLIGHT_DILATE_PX, HIGHLIGHT_OUTLIER_SD, MAX_MASKED_FRACTION, MAX_UNTRUSTED_COLUMN_FRACTION,
                         MIN_VALID_ROWS_FRACTION, HighlightError, SaturationReport, dilate_mask, fill_along_x,
                         full_scale_dn, mask_report, ratio_outliers, shift_mask)

__all__ = ["PSConfig", "PairResult", "Reconstructor", "reconstruct_pair", "mismatch_curve",
           "ProfileStitcher", "normalise", "PSError", "ProfileMeasurement", "measure_profile", "detrended_marks",
           "APPENDIX_A_FOCAL_PX", "APPENDIX_A_K1"]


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


class Reconstructor(ColumnProfiler):
    """Pair reconstruction with the undistortion maps prepared once for a frame size.

    ``dilate_px``, ``min_valid_rows_fraction``, ``outlier_sd``: the highlight mask, and
    ``max_untrusted_column_fraction``, ``max_masked_fraction``: when a pair is refused (``saturation``)."""

    def __init__(self, config: PSConfig, shape: tuple[int, int], *, dilate_px: int = HIGHLIGHT_DILATE_PX,
                 min_valid_rows_fraction: float = MIN_VALID_ROWS_FRACTION,
                 outlier_sd: float = HIGHLIGHT_OUTLIER_SD,
                 max_untrusted_column_fraction: float = MAX_UNTRUSTED_COLUMN_FRACTION,
                 max_masked_fraction: float = MAX_MASKED_FRACTION):
        config = config.validate()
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
        super().__init__(config, shape, min_valid_rows_fraction=min_valid_rows_fraction)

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
        joint = dilate_mask(s1 | shift_mask(s2, -shift_px), self.dilate_px)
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
        a = self.column_profile(image2, shift_mask(mask, f))[np.clip(j + f, 0, cols - 1)]
        if t == 0.0:
            return first, i1, a
        b = self.column_profile(image2, shift_mask(mask, f + 1))[np.clip(j + f + 1, 0, cols - 1)]
        return first, i1, (1.0 - t) * a + t * b

    def mismatch_profiles(self, image1, image2, shift_px: float, full_dn: int | None):
        """Whole-frame column profiles for ``mismatch_curve``: the highlights masked (image 2 with
        the mask shifted by D) and untrusted columns filled along x."""
        self._check_shift(shift_px)
        mask = self.highlight_mask(image1, image2, shift_px, full_dn)
        if mask is None:
            return self.column_profile(image1), self.column_profile(image2)
        out = []
        for img, m in ((image1, mask), (image2, shift_mask(mask, shift_px))):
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
