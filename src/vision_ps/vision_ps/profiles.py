"""Profiles along the workpiece: stitching successive pairs and measuring a profile like a pair (thesis ch. 4).

``ProfileStitcher`` joins the nominal-scale profiles of successive pairs; ``measure_profile`` then does
what ``photometric.Reconstructor.pair_from_profiles`` does for one pair: form removal, cuttermarks,
absolute scale from the knife radius (``marks.height_scale``), eq. 8.2 and R_max.  Pure numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import marks as marks_mod
from .integration import detrend
from .ps_config import PSConfig, PSError

__all__ = ["normalise", "ProfileMeasurement", "measure_profile", "detrended_marks", "ProfileStitcher"]


def normalise(heights) -> np.ndarray:
    """Heights mapped onto [-1, 1] (what SurfaceProfile carries when normalised)."""
    h = np.asarray(heights, np.float64)
    lo, hi = float(h.min()), float(h.max())
    return np.zeros_like(h) if hi <= lo else 2.0 * (h - lo) / (hi - lo) - 1.0


@dataclass
class ProfileMeasurement:
    """A (stitched) profile measured like a pair: heights in um or normalised, its marks."""

    height: np.ndarray
    height_units: str  # "um" or "normalised"
    marks: marks_mod.CutterMarks  # heights in height_units (heights_normalised if not um)
    scale: float | None
    scale_spread: float | None
    width_sd_mm: float
    rmax: float  # in height_units


def measure_profile(x_mm, height_ps_um, config: PSConfig, knife=None,
                    marks: marks_mod.CutterMarks | None = None) -> ProfileMeasurement:
    """``pair_from_profiles``' second half for any profile at the nominal PS scale (e.g. the
    ``ProfileStitcher`` output of successive pairs): form removal, marks, absolute scale from
    the knife radius (per knife with ``knife``, 0-based per mark, -1 unknown), eq. 8.2, R_max.
    ``marks``: the marks of ``height_ps_um`` (after form removal) if already extracted."""
    cfg = config.validate()
    z = detrend(np.asarray(height_ps_um, np.float64), cfg.detrend_order)
    x = np.asarray(x_mm, np.float64)
    mk = marks if marks is not None else marks_mod.extract_marks(x, z, pitch_mm=cfg.pitch_mm)
    scale = spread = None
    if cfg.radius_mm is not None and len(mk):
        s, sp = marks_mod.height_scale(mk, cfg.radius_mm, cfg.cut_feed_mm_s, cfg.rpm, knife)
        if math.isfinite(s) and s > 0:
            scale, spread = s, sp
    if scale is not None:
        height, units = (z - z.min()) * scale, "um"
        mk = mk.rescaled_heights(scale, float(z.min()), normalised=False)
    else:
        height, units = normalise(z), "normalised"
        rng = float(z.max() - z.min())
        mk = mk.rescaled_heights(2.0 / rng if rng > 0 else 0.0, float(z.min()), -1.0, normalised=True)
    sd = marks_mod.width_sd_mm(mk.width_mm, cfg.pitch_mm) if len(mk) else float("nan")
    return ProfileMeasurement(height, units, mk, scale, spread, sd, marks_mod.rmax(height))


def detrended_marks(x_mm, height_ps_um, config: PSConfig) -> marks_mod.CutterMarks:
    """The marks ``measure_profile`` finds (before scaling), e.g. to attribute knives first."""
    z = detrend(np.asarray(height_ps_um, np.float64), config.detrend_order)
    return marks_mod.extract_marks(np.asarray(x_mm, np.float64), z, pitch_mm=config.pitch_mm)


class ProfileStitcher:
    """Joins the profiles of successive pairs into one profile along the workpiece.

    Positions are in any frame fixed to the workpiece (e.g. image x minus table travel).  Each
    new segment gets the offset and tilt (FC leaves both undetermined) that best fit the
    profile already stitched where they overlap, then overlapping samples are averaged.
    ``taper_mm`` > 0 weights each segment down linearly over that length from its ends
    (feathering), so a segment's small disagreement enters gradually instead of as a step
    at its edge (a step there looks like a cusp to ``marks.find_cusps``); 0: plain average.
    """

    def __init__(self, spacing_mm: float, taper_mm: float = 0.0):
        if not (math.isfinite(spacing_mm) and spacing_mm > 0):
            raise PSError(f"spacing_mm: got {spacing_mm!r}; expected a finite spacing > 0")
        if not (math.isfinite(taper_mm) and taper_mm >= 0):
            raise PSError(f"taper_mm: got {taper_mm!r}; expected a finite length >= 0")
        self.spacing_mm = float(spacing_mm)
        self.taper_mm = float(taper_mm)
        self._origin = None
        self._sum = np.zeros(0)
        self._count = np.zeros(0)
        self.gaps = 0

    def add(self, start_mm: float, heights, spacing_mm: float | None = None) -> None:
        h = np.asarray(heights, np.float64)
        step = self.spacing_mm if spacing_mm is None else float(spacing_mm)
        if h.size < 2:
            return
        if self._origin is None:
            self._origin = float(start_mm)
        g0 = int(math.ceil((start_mm - self._origin) / self.spacing_mm - 1e-9))
        g1 = int(math.floor((start_mm + step * (h.size - 1) - self._origin) / self.spacing_mm + 1e-9))
        if g1 < g0:
            return
        grid = self._origin + self.spacing_mm * np.arange(g0, g1 + 1)
        seg = np.interp(grid, start_mm + step * np.arange(h.size), h)
        if g0 < 0:  # grow to the left
            pad = -g0
            self._sum = np.concatenate((np.zeros(pad), self._sum))
            self._count = np.concatenate((np.zeros(pad), self._count))
            self._origin -= pad * self.spacing_mm
            g1 += pad
            g0 = 0
        if g1 + 1 > self._sum.size:
            extra = g1 + 1 - self._sum.size
            self._sum = np.concatenate((self._sum, np.zeros(extra)))
            self._count = np.concatenate((self._count, np.zeros(extra)))
        sl = slice(g0, g1 + 1)
        have = self._count[sl] > 0
        if have.sum() >= 8:
            cur = self._sum[sl][have] / self._count[sl][have]
            t = grid[have]
            a = np.vstack((np.ones_like(t), t - t.mean())).T
            coef, *_ = np.linalg.lstsq(a, cur - seg[have], rcond=None)
            seg = seg + coef[0] + coef[1] * (grid - t.mean())
        elif self._count.any():
            self.gaps += 1
        if self.taper_mm > 0:
            k = np.arange(seg.size, dtype=np.float64)
            edge = np.minimum(k, seg.size - 1 - k) + 1.0
            w = np.clip(edge / (self.taper_mm / self.spacing_mm + 1.0), 1e-3, 1.0)
            self._sum[sl] += seg * w
            self._count[sl] += w
        else:
            self._sum[sl] += seg
            self._count[sl] += 1

    def profile(self) -> tuple[np.ndarray, np.ndarray]:
        """(x_mm, heights) where at least one segment contributed."""
        if self._origin is None:
            return np.zeros(0), np.zeros(0)
        ok = self._count > 0
        x = self._origin + self.spacing_mm * np.arange(self._sum.size)
        return x[ok], self._sum[ok] / self._count[ok]
