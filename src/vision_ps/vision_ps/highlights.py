"""Specular highlights on simulated frames: glossy facets that clip the camera (simulation only).

Planed wood under a low-angle light is not wholly Lambertian (eq. 4.1): cut fibres, rays and resin
have smooth facets that mirror the light into the camera when their normal bisects the light and
the view direction.  Under a light at zenith sigma the bisector is tilted sigma / 2 towards the
light (40 deg at the thesis' 80 deg), far steeper than the marks (slopes of a few 0.01), so the
highlights come from the facets, not from the profile, and a facet lit by light 0 stays dark under
the opposite light 1.

Model.  Only the facets near a mirror direction are modelled (the others' off-specular light is
below the noise and part of the albedo): each is turned towards one light, its normal that light's
half vector h (light and camera, +z) tilted by ``tilt_sd_deg``.  Facets are fixed on the workpiece
(workpiece x, row coordinate w from the optical axis), scattered uniformly in random order, each a
flat elliptical patch elongated along the grain (the feed direction, ``length_mm``; ``width_mm``
across the rows) imaged through a Gaussian point spread of ``PSF_PX``: sharp-edged, so the unclipped
rim of a clipped patch is about the point spread and the motion blur wide.  Brightness under a
light: the energy-normalised Blinn-Phong lobe, max(n . h, 0)^n, its peak ``peak_ratio`` (Fresnel
reflectance, lobe width) times the Lambertian level of the frame (its median DN), so a facet
clips or not by physics, not by a chosen gain.  The patches move with the table, are smeared by
the exposure's motion blur and added to a rendered frame (``camera_sim.CameraSim.frame``) in DN,
clipped at full scale as the full well would.  ``highlight_frames`` takes the first k facets, k
the smallest for which the chosen fraction of the pixels is clipped (the number a user reads off
a real frame).  Placed on the pinhole image (distortion moves them < 2 px, irrelevant for scattered
facets).  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .lighting import light_matrix

__all__ = ["GlossyFacets", "HighlightError", "glossy_facets", "half_vector", "lobe", "specular_map", "add_highlights",
           "highlight_frames", "peak_ratio"]

SHININESS = 100.0  # Blinn-Phong exponent: lobe half width ~7 deg, a glossy (lacquer-like) facet
PSF_PX = 0.7       # optics' point spread, Gaussian sigma [px]
FRESNEL = 0.05     # reflectance of a cell-wall/resin facet (refractive index ~1.5) at ~40 deg incidence
DIFFUSE_ALBEDO = 0.5  # albedo of the wood around it (the Lambertian level the peak is scaled to)


class HighlightError(ValueError):
    """Invalid highlight input: says what, where and what was expected."""


@dataclass(frozen=True)
class GlossyFacets:
    """Glossy facets on the workpiece: centres, normals (unit, z up) and the spot shape."""

    x_mm: np.ndarray       # workpiece x
    w_mm: np.ndarray       # across the rows, from the optical axis
    normal: np.ndarray     # (n, 3)
    length_mm: float       # patch length along the feed (the grain)
    width_mm: float        # patch width across the rows


def half_vector(zenith_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit bisector of the light direction (``lighting.light_matrix``) and the camera (+z)."""
    h = light_matrix(zenith_deg, [azimuth_deg])[0] + np.array([0.0, 0.0, 1.0])
    return h / np.linalg.norm(h)


def glossy_facets(x_range_mm, w_half_mm: float, zenith_deg: float, azimuths_deg, *,
                  density_per_mm2: float = 200.0, tilt_sd_deg: float = 3.0, length_mm: float = 0.5,
                  width_mm: float = 0.15, seed: int = 0) -> GlossyFacets:
    """Facets scattered uniformly (in random order) over x_range_mm x [-w_half_mm, w_half_mm],
    each turned towards one of the lights: its normal the light's half vector tilted by a
    normal angle of sd ``tilt_sd_deg`` (module docstring: only the facets near a mirror
    direction are modelled)."""
    x0, x1 = map(float, x_range_mm)
    for name, v in (("density_per_mm2", density_per_mm2), ("tilt_sd_deg", tilt_sd_deg), ("length_mm", length_mm),
                    ("width_mm", width_mm), ("w_half_mm", w_half_mm)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise HighlightError(f"glossy_facets {name}: got {v!r}; expected a finite value > 0")
    if not x1 > x0:
        raise HighlightError(f"glossy_facets x_range_mm: got {x_range_mm!r}; expected (lo, hi) with hi > lo")
    az = tuple(azimuths_deg)
    if not az:
        raise HighlightError("glossy_facets azimuths_deg: got none; expected the lights' azimuths")
    rng = np.random.default_rng(seed)
    n = int(rng.poisson(density_per_mm2 * (x1 - x0) * 2.0 * w_half_mm))
    h = np.stack([half_vector(zenith_deg, a) for a in az])[rng.integers(0, len(az), n)]
    tilt = np.radians(tilt_sd_deg) * rng.standard_normal((n, 2))
    normal = h + np.column_stack((tilt, np.zeros(n)))  # small rotation about x and y
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return GlossyFacets(rng.uniform(x0, x1, n), rng.uniform(-w_half_mm, w_half_mm, n), normal,
                        float(length_mm), float(width_mm))


def lobe(normal, zenith_deg: float, azimuth_deg: float, shininess: float = SHININESS) -> np.ndarray:
    """Blinn-Phong lobe max(n . h, 0)^shininess for a light at (zenith, azimuth), camera along +z.

    Directions in image coordinates (azimuth from image +x, ``lighting.light_matrix``)."""
    h = half_vector(zenith_deg, azimuth_deg)
    return np.maximum(np.asarray(normal, np.float64) @ h, 0.0) ** float(shininess)


def specular_map(sim, facets: GlossyFacets, table_mm: float, light_index: int, *, blur_mm: float = 0.0,
                 shininess: float = SHININESS, psf_px: float = PSF_PX) -> np.ndarray:
    """Relative specular radiance per pixel (a facet lit head-on is 1 inside its patch) of
    ``sim``'s camera with the table at ``table_mm`` at mid-exposure, smeared over ``blur_mm``."""
    cam, lights = sim.camera, sim.lights
    if not 0 <= light_index < len(lights.azimuths_deg):
        raise HighlightError(f"light_index: got {light_index}; expected 0..{len(lights.azimuths_deg) - 1}")
    rows, cols = cam.height_px, cam.width_px
    ppm = cam.px_per_mm
    cx, cy = cam.principal
    # Image x runs along -x: workpiece x = P - offset - (image x - cx) (camera_sim.workpiece_x_mm).
    col = (float(table_mm) - sim.view_offset_mm - facets.x_mm) * ppm + cx
    row = facets.w_mm * ppm + cy
    weight = lobe(facets.normal, lights.zenith_deg, lights.azimuths_deg[light_index], shininess)
    pad = 4.0 * max(facets.length_mm, facets.width_mm, abs(blur_mm)) * ppm
    near = (col > -pad) & (col < cols + pad) & (row > -pad) & (row < rows + pad) & (weight > 1e-6)
    p = int(math.ceil(pad))
    acc = np.zeros((rows + 2 * p, cols + 2 * p), np.float32)
    ri = np.rint(row[near]).astype(int) + p
    ci = np.rint(col[near]).astype(int) + p
    ok = (ri >= 0) & (ri < acc.shape[0]) & (ci >= 0) & (ci < acc.shape[1])
    np.add.at(acc, (ri[ok], ci[ok]), weight[near][ok].astype(np.float32))
    ax, ay = facets.length_mm * ppm / 2.0, facets.width_mm * ppm / 2.0  # semi-axes [px]
    patch = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * int(round(ax)) + 1, 2 * int(round(ay)) + 1))
    acc = cv2.filter2D(acc, -1, patch.astype(np.float32), borderType=cv2.BORDER_CONSTANT)
    if psf_px > 0:
        acc = cv2.GaussianBlur(acc, (0, 0), sigmaX=psf_px, borderType=cv2.BORDER_CONSTANT)
    blur_px = abs(float(blur_mm)) * ppm
    if blur_px > 1.0:
        k = int(round(blur_px))
        acc = cv2.blur(acc, (k, 1), borderType=cv2.BORDER_CONSTANT)
    return acc[p:p + rows, p:p + cols]


def peak_ratio(zenith_deg: float, shininess: float = SHININESS, fresnel: float = FRESNEL,
               albedo: float = DIFFUSE_ALBEDO) -> float:
    """Radiance of a facet lit head-on (n = h) over the Lambertian radiance of the flat surface.

    Energy-normalised Blinn-Phong, R (n + 8) / (8 pi) E cos(theta_i), against rho E cos(sigma) / pi
    (eq. 4.1), theta_i = sigma / 2 at n = h."""
    s = math.radians(zenith_deg)
    return fresnel * (shininess + 8.0) / 8.0 * math.cos(s / 2.0) / (albedo * math.cos(s))


def add_highlights(image, spec_dn, max_dn: int) -> np.ndarray:
    """``image`` + ``spec_dn`` clipped at ``max_dn`` (the full well), in the image's dtype."""
    img = np.asarray(image)
    spec = np.asarray(spec_dn, np.float32)
    if spec.shape != img.shape:
        raise HighlightError(f"specular map: got shape {spec.shape}; expected {img.shape} like the image")
    return np.clip(np.rint(img.astype(np.float32) + spec), 0, max_dn).astype(img.dtype)


def _subset(facets: GlossyFacets, k: int) -> GlossyFacets:
    return dataclasses.replace(facets, x_mm=facets.x_mm[:k], w_mm=facets.w_mm[:k], normal=facets.normal[:k])


def highlight_frames(sim, frames, facets: GlossyFacets, saturated_fraction: float, *,
                     shininess: float = SHININESS, fresnel: float = FRESNEL, albedo: float = DIFFUSE_ALBEDO):
    """``frames`` (``camera_sim.SimFrame`` of ``sim``) with the highlights of their lights, and
    the facets used: the first k of ``facets`` (they are in random order), the smallest k for
    which the mean saturated fraction over the frames reaches ``saturated_fraction``.

    A facet's DN: ``peak_ratio`` x the frame's median DN (the Lambertian level) x its lobe."""
    if not 0 < saturated_fraction < 1:
        raise HighlightError(f"saturated_fraction: got {saturated_fraction!r}; expected 0 < f < 1")
    full = sim.camera.max_dn
    ratio = peak_ratio(sim.lights.zenith_deg, shininess, fresnel, albedo)

    def render(k):
        sub = _subset(facets, k)
        out = []
        for f in frames:
            spec = specular_map(sim, sub, f.table_mm, f.light_index, blur_mm=f.speed_mm_s * f.exposure_s,
                                shininess=shininess)
            level = float(np.median(f.image))
            out.append(add_highlights(f.image, spec * np.float32(ratio * level), full))
        return out, float(np.mean([np.mean(im >= full) for im in out]))

    lo, hi = 0, facets.x_mm.size
    images, got = render(hi)
    if got < saturated_fraction:
        raise HighlightError(f"saturated_fraction {saturated_fraction:g}: all {hi} facets saturate only "
                             f"{got:.4f} of the pixels; expected more facets (density_per_mm2)")
    while hi - lo > 1:   # the saturated fraction grows with the facets used
        mid = (lo + hi) // 2
        ims, g = render(mid)
        if g >= saturated_fraction:
            hi, images, got = mid, ims, g
        else:
            lo = mid
    return [dataclasses.replace(f, image=im) for f, im in zip(frames, images)], _subset(facets, hi)
