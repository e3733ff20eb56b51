"""Column intensity profiles of photometric frames through the lens model (thesis eq. 4.8, 4.11-4.12).

``ColumnProfiler`` prepares OpenCV's undistortion maps (eq. 4.11, or eq. 4.12 with k1 only, on
normalised coordinates as Appendix A's k1) once for a frame size and gives each frame's undistorted
column average I(j) (eq. 4.8), optionally over the pixels a highlight mask keeps (``saturation``: NaN
where fewer than ``min_valid_rows_fraction`` of a column's rows remain).

Choices.  Only column averages are needed and averaging is linear, so the default ``undistort_mode``
("auto") does not remap whole frames: it sums the raw frame over bands of rows and resamples each band's
sums along x with the band's mean source-x map (``bands``), the rows keeping their band, as long as the
y map moves no row by more than ``BANDS_MAX_ROW_SHIFT_PX`` (else ``remap``: the full remap); the bands
are halved until no pixel's x map is more than ``BAND_TOLERANCE_PX`` off its band's.  Each column is
divided by its count of valid (inside the source frame) pixels.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import cv2
import numpy as np

from .ps_config import PSConfig, PSError
from .ps_equations import column_average, default_camera_matrix
from .saturation import MIN_VALID_ROWS_FRACTION

__all__ = ["ColumnProfiler", "BANDS_MAX_ROW_SHIFT_PX", "BAND_TOLERANCE_PX"]

BANDS_MAX_ROW_SHIFT_PX = 4.0  # "auto": beyond this the band approximation loses accuracy
BAND_TOLERANCE_PX = 0.05


class ColumnProfiler:
    """Undistorted column averages (eq. 4.8, 4.11-4.12) of frames of one size, the maps prepared once."""

    def __init__(self, config: PSConfig, shape: tuple[int, int], *,
                 min_valid_rows_fraction: float = MIN_VALID_ROWS_FRACTION):
        self.config = config.validate()
        if not 0 < min_valid_rows_fraction <= 1:
            raise PSError(f"min_valid_rows_fraction: got {min_valid_rows_fraction!r}; expected 0 < f <= 1")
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
