"""Registration of photometric frames by the feed encoder (thesis section 4.6, eq. 4.14-4.15).

Optical flow cannot match frames lit from different directions (section 4.6), so the frames
are matched by the workpiece displacement the encoder measured between the two triggers.
Convention: the workpiece moves towards higher column index, so a surface point at column j of
image 1 is at column j + D of image 2.  Pure numpy, no ROS.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["displacement_mm", "displacement_px", "shift_from_counts", "overlap", "shift_profile",
           "shift_image"]


def displacement_mm(e1_mm: float, e2_mm: float) -> float:
    """l = e2 - e1 (eq. 4.14): workpiece travel between the two triggers."""
    return float(e2_mm) - float(e1_mm)


def displacement_px(l_mm: float, px_per_mm: float) -> float:
    """d_pixel = S_R * l (eq. 4.15)."""
    return float(px_per_mm) * float(l_mm)


def shift_from_counts(counts: float, px_per_count: float = 0.2425) -> float:
    """Eq. 4.14-4.15 with the encoder calibrated directly in px per count (section 4.6.1)."""
    return float(counts) * float(px_per_count)


def overlap(width_px: int, shift_px: float) -> tuple[int, int]:
    """Columns j of image 1 (first, count) whose partner j + D lies inside image 2."""
    first = max(0, int(math.ceil(-shift_px - 1e-9)))
    last = min(width_px - 1, int(math.floor(width_px - 1 - shift_px + 1e-9)))
    return first, max(0, last - first + 1)


def shift_profile(profile, shift_px: float, first: int, count: int) -> np.ndarray:
    """Values of a column profile at j + D for j = first .. first + count - 1 (linear)."""
    prof = np.asarray(profile, np.float64)
    j = first + np.arange(count, dtype=np.float64) + shift_px
    return np.interp(j, np.arange(prof.size, dtype=np.float64), prof)


def shift_image(image, shift_px: float, first: int, count: int) -> np.ndarray:
    """Columns j + D of a 2-D image for j = first .. first + count - 1 (linear along the rows)."""
    img = np.asarray(image, np.float32)
    base = first + shift_px
    i0 = int(math.floor(base))
    frac = np.float32(base - i0)
    a = img[:, i0:i0 + count]
    if frac < 1e-6:
        return a.copy()
    b = img[:, i0 + 1:i0 + 1 + count]
    if b.shape[1] < count:  # last column exactly at the edge
        b = np.concatenate((b, img[:, -1:].repeat(count - b.shape[1], 1)), axis=1)
    return a + frac * (b - a)
