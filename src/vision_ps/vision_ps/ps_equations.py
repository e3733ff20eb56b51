"""The per-profile equations of dynamic photometric stereo (thesis chapter 4), one function each.

Lens distortion (``undistort``: eq. 4.12, k1 only, or the full Brown model, eq. 4.11; Appendix A's
camera matrix, ``default_camera_matrix``), column averages (eq. 4.8), the photometric-stereo gradient of
a pair (eq. 4.7) and the shape-from-shading gradient of one image (eq. 4.10), the three-image composite
albedo (eq. 4.4) and its scaled spread (section 4.5), correlation (eq. 4.13) and height from the
gradient by Frankot-Chellappa integration with form removal (section 4.2.4, ``integration``).

Distortion: Appendix A's k1 = -0.11749 comes from the Caltech toolbox, i.e. it applies to normalised
image coordinates ((u - c) / f), as OpenCV's does; eq. 4.12 written in pixels would displace a corner
pixel by ~10^4 px.  Azimuths are measured from image +x (``lighting``).  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .albedo import scaled_sd
from .integration import detrend, frankot_chellappa_1d
from .lighting import light_matrix
from .ps_config import APPENDIX_A_FOCAL_PX, PSError

__all__ = ["default_camera_matrix", "undistort", "column_average", "ps_gradient", "sfs_gradient",
           "composite_albedo", "scaled_albedo_sd", "correlation", "profile_from_gradient"]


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
