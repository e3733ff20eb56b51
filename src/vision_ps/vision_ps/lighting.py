"""Collimated lights and Lambertian reflection (thesis section 4.2, eq. 4.1-4.3).

Frame: x along the image columns (the feed direction), y along the rows, z towards the camera.
The azimuth tau is measured in the xy plane from +x (towards higher column index), the zenith
sigma from the camera axis (Figure 4.1).  A light vector points from the surface to the light.
Pure numpy, no ROS.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["light_direction", "light_matrix", "lambert", "ps_azimuths_problem", "ZENITH_DEG", "AZIMUTHS_DEG"]

ZENITH_DEG = 80.0  # section 4.4/4.5: optimum 80-85 deg; 80 deg used for Table 4.1
AZIMUTHS_DEG = (0.0, 180.0, 150.0)  # PS pair (Fig. 4.2) and the third light for albedo (sec. 4.5)


def ps_azimuths_problem(azimuths_deg) -> str | None:
    """Why these azimuths cannot light a photometric pair, or None: at least two finite azimuths, and
    lights 0 and 1 with cos(t1) != cos(t2), or eq. 4.7 has no solution."""
    az = list(azimuths_deg)
    if len(az) < 2 or not all(math.isfinite(a) for a in az):
        return f"{az}: expected at least two finite azimuths"
    if abs(math.cos(math.radians(az[0])) - math.cos(math.radians(az[1]))) < 1e-6:
        return f"{az}: lights 0 and 1 need cos(t1) != cos(t2) (eq. 4.7)"
    return None


def light_direction(zenith_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector towards a distant (collimated) light: (sin s cos t, sin s sin t, cos s)."""
    s, t = math.radians(zenith_deg), math.radians(azimuth_deg)
    return np.array([math.sin(s) * math.cos(t), math.sin(s) * math.sin(t), math.cos(s)])


def light_matrix(zenith_deg: float, azimuths_deg) -> np.ndarray:
    """Rows are the light vectors s_1..s_k: the matrix [s] of eq. 4.2."""
    return np.array([light_direction(zenith_deg, a) for a in azimuths_deg])


def lambert(p, q, zenith_deg: float, azimuth_deg: float, albedo=1.0, intensity: float = 1.0,
            diffuse_fraction: float = 0.0):
    """Reflected intensity of eq. 4.1, clipped at 0 where the light is behind the surface.

    ``diffuse_fraction`` (kappa, default 0 = pure eq. 4.1) models light that wood scatters
    under its surface and re-emits regardless of the local slope:
    I = I_o rho [(1 - kappa) max(0, n.s) + kappa cos(sigma)].  It leaves the composite albedo
    of eq. 4.4 unchanged (n is close to z) but scales the eq. 4.7 gradient by ~(1 - kappa); it
    is one physical reason why the thesis could only report normalised heights.
    """
    s, t = math.radians(zenith_deg), math.radians(azimuth_deg)
    p = np.asarray(p)
    q = np.asarray(q)
    shade = (-p * (math.cos(t) * math.sin(s)) - q * (math.sin(t) * math.sin(s)) + math.cos(s))
    shade = shade / np.sqrt(p * p + q * q + 1.0)  # eq. 4.1
    shade = np.maximum(shade, 0.0)
    if diffuse_fraction:
        shade = (1.0 - diffuse_fraction) * shade + diffuse_fraction * math.cos(s)
    return intensity * albedo * shade
