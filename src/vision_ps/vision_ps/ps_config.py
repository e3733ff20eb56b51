"""Configuration and errors of the photometric-stereo reconstruction (``photometric``), no ROS.

``PSConfig`` holds everything a pair reconstruction needs besides the frames: resolution, light
geometry (zenith, azimuths), Appendix A's lens (focal length, k1 on normalised coordinates, eq. 4.12)
and, for absolute heights, the knife radius and the cutting feed and speed (``marks.height_scale``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PSConfig", "PSError", "APPENDIX_A_FOCAL_PX", "APPENDIX_A_K1"]

APPENDIX_A_FOCAL_PX = (4602.48067, 4606.12577)
APPENDIX_A_K1 = -0.11749


class PSError(ValueError):
    """Bad reconstruction input: the message names what, where and what was expected."""


@dataclass(frozen=True)
class PSConfig:
    """Everything the reconstruction needs besides the frames."""

    px_per_mm: float
    zenith_deg: float = 80.0
    azimuths_deg: tuple[float, ...] = (0.0, 180.0, 150.0)  # image 1, image 2 (, image 3)
    focal_px: tuple[float, float] = APPENDIX_A_FOCAL_PX
    principal_px: tuple[float, float] | None = None  # None: image centre
    dist_coeffs: tuple[float, ...] = (APPENDIX_A_K1,)  # k1 only (eq. 4.12) or 5 (eq. 4.11)
    radius_mm: float | tuple[float, ...] | None = None  # knife radius: absolute scale
    cut_feed_mm_s: float | None = None  # cutting feed and speed refine R_c (marks module)
    rpm: float | None = None
    pitch_mm: float | None = None  # desired pitch (eq. 8.2 reference, mark spacing hint)
    detrend_order: int = 1
    undistort_mode: str = "auto"  # "bands": column-sum fast path; "remap": full cv2.remap;
    # "auto": bands unless the lens moves rows by more than BANDS_MAX_ROW_SHIFT_PX
    band_rows: int = 30  # largest band; halved until the x map varies < 0.05 px inside a band

    def validate(self) -> "PSConfig":
        def bad(name, value, expected):
            raise PSError(f"{name}: got {value!r}; expected {expected}")
        if not (isinstance(self.px_per_mm, (int, float)) and math.isfinite(self.px_per_mm)
                and self.px_per_mm > 0):
            bad("px_per_mm", self.px_per_mm, "a finite resolution > 0 px/mm")
        if not (isinstance(self.zenith_deg, (int, float)) and 0 < self.zenith_deg < 90):
            bad("zenith_deg", self.zenith_deg, "0 < zenith < 90 deg")
        if len(self.azimuths_deg) < 2:
            bad("azimuths_deg", self.azimuths_deg, "at least two azimuths (image 1, image 2)")
        if self.undistort_mode not in ("auto", "bands", "remap"):
            bad("undistort_mode", self.undistort_mode, "'auto', 'bands' or 'remap'")
        if not (isinstance(self.band_rows, int) and self.band_rows >= 1):
            bad("band_rows", self.band_rows, "an integer >= 1")
        if len(self.dist_coeffs) not in (1, 4, 5, 8):
            bad("dist_coeffs", self.dist_coeffs, "k1 alone or OpenCV's 4/5/8 coefficients")
        if self.radius_mm is not None:
            for r in np.atleast_1d(self.radius_mm):
                if not (math.isfinite(float(r)) and float(r) > 0):
                    bad("radius_mm", self.radius_mm, "finite knife radii > 0 mm")
        return self

    def dist_vector(self) -> np.ndarray:
        d = np.asarray(self.dist_coeffs, np.float64)
        return np.array([d[0], 0.0, 0.0, 0.0, 0.0]) if d.size == 1 else d
