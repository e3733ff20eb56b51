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
           "shift_image", "exposure_offset_mm", "image_to_workpiece_mm"]


def displacement_mm(e1_mm: float, e2_mm: float) -> float:
    """l = e2 - e1 (eq. 4.14): workpiece travel between the two triggers."""
    return float(e2_mm) - float(e1_mm)


def displacement_px(l_mm: float, px_per_mm: float) -> float:
    """d_pixel = S_R * l (eq. 4.15)."""
    return float(px_per_mm) * float(l_mm)


def shift_from_counts(counts: float, px_per_count: float = 0.2425) -> float:
    """Eq. 4.14-4.15 with the encoder calibrated directly in px per count (section 4.6.1)."""
    return float(counts) * float(px_per_count)


def exposure_offset_mm(speed_mm_s: float, exposure_s: float, latency_s: float = 0.0) -> float:
    """How far the workpiece is past its trigger position at mid-exposure: v (latency + t_e/2).

    Both frames of a pair share it (so D is unaffected), but a profile's position on the
    workpiece, e.g. against a static reference, should include it.
    """
    return float(speed_mm_s) * (float(latency_s) + 0.5 * float(exposure_s))


def image_to_workpiece_mm(image_x_mm, table_mm: float, view_offset_mm: float,
                          centre_column_px: float, px_per_mm: float):
    """Workpiece x (the project's frame: table position when that point was cut, + = feed)
    of undistorted image x (mm from column 0), with the table at ``table_mm`` at mid-exposure
    and the camera axis ``view_offset_mm`` downstream of the cutterhead axis.  Image x runs
    along the feed, so it maps to decreasing workpiece x."""
    return table_mm - view_offset_mm - (np.asarray(image_x_mm, np.float64)
                                        - centre_column_px / px_per_mm)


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
