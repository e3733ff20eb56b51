"""Point-by-point albedo of planed wood: a generative texture per species (thesis section 4.5).

The thesis measures how uneven the albedo is by the standard deviation of the composite albedo
(eq. 4.4) after dividing it by its maximum (section 4.5, Table 4.1).  This module makes albedo
fields whose section-4.5 statistic, as the three-image pipeline would measure it, equals a
chosen value, with a texture shaped like the species:

* growth bands along the grain (latewood darker), drifting across the rows with the grain slope;
* cathedral figure: on a flat-sawn board the same rings emerge as nested arches, so part of the
  band pattern varies along the feed direction and survives column averaging (eq. 4.8);
* pores (vessels, elongated along the grain; in ring-porous oak only in the earlywood), ray
  flecks and resin canals as dark spots;
* fibre speckle.

Each component is a darkness map in [0, 1]; they combine as D = 1 - prod(1 - w_k D_k) (minimum
0: the clearest wood) and rho = rho_0 max(1 - c D, floor).  The contrast c is solved (Brent) so
that the scaled standard deviation, including the pixel noise the camera adds to the composite
albedo (``noise_rel``), equals the target.  Large spreads need a bimodal texture (clear
earlywood next to dark latewood bands), which the band components provide.  The species
presets fix the texture's shape; their ``default_sd`` is the calibration target taken from one
Table 4.1 sample each.

Bound: values scaled into [0, 1] cannot have a standard deviation above 0.5 (half the pixels at
0, half at 1), so Table 4.1's ramin sample 4 (0.5234) is not reachable by any albedo field;
asking for it raises ``AlbedoError``.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import brentq

__all__ = ["SpeciesTexture", "SPECIES", "AlbedoField", "AlbedoError", "darkness_map",
           "make_albedo", "scaled_sd", "calibrate_contrast", "species_texture"]

ALBEDO_FLOOR = 0.02  # darkest scaled albedo (a pore is dark, not black)


class AlbedoError(ValueError):
    """An albedo request that cannot be met (message: what, value, what is possible)."""


@dataclass(frozen=True)
class SpeciesTexture:
    """Shape of a species' albedo texture.  Lengths in mm on the surface; u along the grain."""

    name: str
    base_albedo: float          # rho_0 of the brightest wood
    default_sd: float           # calibration target of the scaled composite-albedo SD (Table 4.1)
    ring_mm: float              # growth-band width across the grain
    latewood_fraction: float    # part of each ring that is latewood
    latewood_transition: float  # part of a ring over which earlywood darkens into latewood
    band_weight: float          # darkness of latewood bands
    grain_slope: float          # drift of the bands across the rows per mm along the grain
    meander_mm: float           # amplitude of slow band meander across the rows
    cathedral_weight: float     # darkness of the arches (cathedral figure)
    cathedral_curv_per_mm: float  # arch curvature: band position u + c (w - w_c)^2
    cathedral_ring_mm: float    # arch spacing along the grain
    pore_density_mm2: float
    pore_length_mm: float
    pore_width_mm: float
    pore_weight: float
    pores_in_earlywood: bool    # ring-porous: vessels only where the band is earlywood
    fleck_density_mm2: float    # rays / resin canals
    fleck_length_mm: float
    fleck_width_mm: float
    fleck_weight: float
    speckle_weight: float
    speckle_length_mm: float
    speckle_width_mm: float


# Shapes are qualitative wood anatomy: diffuse-porous beech and ramin, ring-porous oak (vessels
# in the earlywood), softwood spruce (sharp latewood, a few resin canals).  Along-grain bands
# carry most of the spread; they vanish in the column average (eq. 4.8), whereas grain slope,
# meander, pores, flecks and speckle vary along the feed and disturb SFS (Table 4.1's trend).
# default_sd is the first sample of each species in Table 4.1 (samples 1, 3, 5 and 7): the
# calibration target, not a result.
def _tex(name, base, sd, **kw) -> SpeciesTexture:
    common = dict(ring_mm=3.0, latewood_fraction=0.4, latewood_transition=0.3, band_weight=0.8,
                  grain_slope=0.002, meander_mm=0.05, cathedral_weight=0.0,
                  cathedral_curv_per_mm=0.03, cathedral_ring_mm=6.0, pore_density_mm2=0.0,
                  pore_length_mm=0.6, pore_width_mm=0.15, pore_weight=0.0,
                  pores_in_earlywood=False, fleck_density_mm2=0.0, fleck_length_mm=0.6,
                  fleck_width_mm=0.12, fleck_weight=0.0, speckle_weight=0.05,
                  speckle_length_mm=1.0, speckle_width_mm=0.04)
    common.update(kw)
    return SpeciesTexture(name, base, sd, **common)


SPECIES = {
    "beech": _tex("beech", 0.80, 0.0666, ring_mm=4.0, latewood_fraction=0.3,
                  latewood_transition=0.5, band_weight=0.5, grain_slope=0.003, meander_mm=0.2,
                  pore_density_mm2=3.0, pore_length_mm=0.25, pore_width_mm=0.06, pore_weight=0.15,
                  fleck_density_mm2=1.5, fleck_length_mm=0.6, fleck_width_mm=0.12,
                  fleck_weight=0.3, speckle_weight=0.3),
    "ramin": _tex("ramin", 0.85, 0.3346, ring_mm=5.0, latewood_fraction=0.45,
                  latewood_transition=0.2, band_weight=1.0, meander_mm=0.1,
                  pore_density_mm2=5.0, pore_length_mm=0.6, pore_width_mm=0.15, pore_weight=0.1,
                  speckle_weight=0.1),
    "oak": _tex("oak", 0.65, 0.2723, ring_mm=3.0, latewood_fraction=0.45,
                latewood_transition=0.15, band_weight=1.0, grain_slope=0.0015,
                pore_density_mm2=8.0, pore_length_mm=0.8, pore_width_mm=0.22, pore_weight=0.1, pores_in_earlywood=True,
                fleck_density_mm2=0.5, fleck_length_mm=2.0, fleck_width_mm=0.25,
                fleck_weight=0.03),
    "spruce": _tex("spruce", 0.85, 0.2765, ring_mm=3.0, latewood_fraction=0.3,
                   latewood_transition=0.1, band_weight=0.9, grain_slope=0.0015,
                   pore_density_mm2=0.05, pore_length_mm=1.0, pore_width_mm=0.1, pore_weight=0.5,
                   speckle_weight=0.1),
}


def species_texture(species) -> SpeciesTexture:
    """A preset by name (case-insensitive) or a SpeciesTexture as is."""
    if isinstance(species, SpeciesTexture):
        return species
    key = str(species).lower()
    if key not in SPECIES:
        raise AlbedoError(f"species: got {species!r}; expected one of {', '.join(SPECIES)}")
    return SPECIES[key]


@dataclass(frozen=True)
class AlbedoField:
    """Albedo on a grid in workpiece coordinates: values[row, col] at w0 + row*dw, u0 + col*du."""

    u0_mm: float
    du_mm: float
    w0_mm: float
    dw_mm: float
    values: np.ndarray  # float32, rows across the grain (w), columns along it (u)
    species: str
    contrast: float  # c of rho = rho_0 max(1 - c D, floor)
    target_sd: float


def scaled_sd(values) -> float:
    """Section 4.5: standard deviation of the albedo after dividing by its maximum.

    MATLAB's std2 normalises by N - 1 (ddof=1), as the thesis' numbers were made with it.
    """
    v = np.asarray(values, np.float64).ravel()
    peak = v.max()
    if not peak > 0:
        return float("nan")
    return float(np.std(v / peak, ddof=1))


def _rings(s, ring_mm, latewood_fraction, transition, rng):
    """Latewood darkness in [0, 1] of growth rings along coordinate s (mm), random widths."""
    lo, hi = float(s.min()), float(s.max())
    n = int((hi - lo) / ring_mm * 2) + 8
    widths = ring_mm * rng.lognormal(0.0, 0.3, n)
    bounds = lo - widths[0] * rng.random() + np.concatenate(([0.0], np.cumsum(widths)))
    k = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, n - 1)
    phase = (s - bounds[k]) / widths[k]
    tr = max(transition, 1e-3)
    start = 1.0 - latewood_fraction - tr
    return np.clip((phase - start) / tr, 0.0, 1.0).astype(np.float32)


def _spots(shape, du, dw, density_mm2, length_mm, width_mm, rng, accept=None):
    """Dark elongated spots (pores, rays): Poisson impulses blurred by an anisotropic Gaussian."""
    nw, nu = shape
    area = nw * dw * nu * du
    count = rng.poisson(density_mm2 * area)
    out = np.zeros(shape, np.float32)
    if count == 0:
        return out
    iu = rng.integers(0, nu, count)
    iw = rng.integers(0, nw, count)
    strength = rng.lognormal(0.0, 0.4, count).astype(np.float32)
    if accept is not None:  # keep spots only where accept (0..1) says so
        keep = rng.random(count) < accept[iw, iu]
        iu, iw, strength = iu[keep], iw[keep], strength[keep]
    np.add.at(out, (iw, iu), strength)
    sx = max(length_mm / du / 2.355, 0.5)  # FWHM -> sigma, in grid samples
    sy = max(width_mm / dw / 2.355, 0.5)
    out = cv2.GaussianBlur(out, (0, 0), sigmaX=sx, sigmaY=sy, borderType=cv2.BORDER_REFLECT)
    out *= 2 * math.pi * sx * sy  # an isolated spot peaks at its strength
    return (1.0 - np.exp(-2.0 * out)).astype(np.float32)


def darkness_map(species, shape, du_mm: float, dw_mm: float, u0_mm: float = 0.0,
                 w0_mm: float = 0.0, seed: int = 0) -> np.ndarray:
    """Combined darkness D in [0, 1] (min 0) of a species texture on a (rows, cols) grid."""
    tex = species_texture(species)
    rng = np.random.default_rng(seed)
    nw, nu = shape
    u = (u0_mm + du_mm * np.arange(nu, dtype=np.float64))[None, :]
    w = (w0_mm + dw_mm * np.arange(nw, dtype=np.float64))[:, None]
    comps = []
    # Growth bands along the grain, with grain slope and a slow meander (stripes in the image).
    lam = 60.0
    s = w + tex.grain_slope * u + tex.meander_mm * np.sin(2 * math.pi * u / lam + rng.random() * 6.3)
    bands = _rings(s, tex.ring_mm, tex.latewood_fraction, tex.latewood_transition, rng)
    comps.append((tex.band_weight, bands))
    # Cathedral figure: the rings emerging as nested arches along the board.
    if tex.cathedral_weight:
        wc = w0_mm + dw_mm * nw * rng.random()
        sc = u + tex.cathedral_curv_per_mm * (w - wc) ** 2
        comps.append((tex.cathedral_weight,
                      _rings(sc, tex.cathedral_ring_mm, tex.latewood_fraction,
                             max(tex.latewood_transition, 0.2), rng)))
    if tex.pore_density_mm2 and tex.pore_weight:
        accept = (1.0 - bands) if tex.pores_in_earlywood else None
        comps.append((tex.pore_weight, _spots(shape, du_mm, dw_mm, tex.pore_density_mm2,
                                              tex.pore_length_mm, tex.pore_width_mm, rng, accept)))
    if tex.fleck_density_mm2 and tex.fleck_weight:
        comps.append((tex.fleck_weight, _spots(shape, du_mm, dw_mm, tex.fleck_density_mm2,
                                               tex.fleck_length_mm, tex.fleck_width_mm, rng)))
    if tex.speckle_weight:
        noise = rng.standard_normal(shape).astype(np.float32)
        sx = max(tex.speckle_length_mm / du_mm / 2.355, 0.5)
        sy = max(tex.speckle_width_mm / dw_mm / 2.355, 0.5)
        noise = cv2.GaussianBlur(noise, (0, 0), sigmaX=sx, sigmaY=sy, borderType=cv2.BORDER_REFLECT)
        noise /= max(float(noise.std()), 1e-12)
        comps.append((tex.speckle_weight, np.clip(0.5 + 0.2 * noise, 0.0, 1.0)))
    keep = np.ones(shape, np.float32)
    for weight, d in comps:
        keep *= 1.0 - np.float32(weight) * d
    dark = 1.0 - keep
    dark -= dark.min()
    return dark.astype(np.float32)


def _contrast(dark: np.ndarray, contrast: float) -> np.ndarray:
    """Scaled albedo a = max(1 - c D, floor) (1 at the clearest wood)."""
    return np.maximum(np.float32(1.0) - np.float32(contrast) * dark, np.float32(ALBEDO_FLOOR))


class _SdModel:
    """Scaled SD (section 4.5) of a = max(1 - c D, floor) times (1 + noise_rel n), for any c,
    averaged over frame-sized windows (each window is scaled by its own maximum)."""

    def __init__(self, windows, noise_rel: float, seed: int):
        self.windows = [np.ascontiguousarray(w, np.float32).ravel() for w in windows]
        self.noise_rel = float(noise_rel)
        rng = np.random.default_rng(seed + 7919)
        self.factors = [(1.0 + np.float32(noise_rel) * rng.standard_normal(w.size, np.float32))
                        if noise_rel else None for w in self.windows]
        self.d = np.concatenate(self.windows)

    def release(self) -> None:
        """Drop the frame-sized copies (the model lives on in the solver's function until collected)."""
        self.windows, self.factors, self.d = [], [], np.zeros(0, np.float32)

    def __call__(self, contrast: float) -> float:
        out = []
        for w, f in zip(self.windows, self.factors):
            a = _contrast(w, contrast)
            out.append(scaled_sd(a if f is None else a * f))
        return float(np.mean(out))


def calibrate_contrast(dark, target_sd: float, noise_rel: float = 0.0, seed: int = 0) -> float:
    """Contrast c such that the scaled SD of max(1 - c D, floor), with the camera's relative
    composite-albedo noise ``noise_rel``, equals ``target_sd`` (Brent on the field itself).
    ``dark``: one darkness map or a list of frame-sized windows of it (SDs averaged)."""
    if not (isinstance(target_sd, (int, float)) and math.isfinite(target_sd) and target_sd > 0):
        raise AlbedoError(f"albedo_sd: got {target_sd!r}; expected a finite value > 0")
    if target_sd >= 0.5:
        raise AlbedoError(f"albedo_sd: got {target_sd:g}; values scaled into [0, 1] (section 4.5) "
                          "have a standard deviation of at most 0.5")
    windows = dark if isinstance(dark, (list, tuple)) else [dark]
    model = _SdModel(windows, noise_rel, seed)
    floor = model(0.0)
    if target_sd <= floor:
        raise AlbedoError(f"albedo_sd: got {target_sd:g}; the camera noise alone gives "
                          f"{floor:.4f} (expected a value above it)")
    dmax = float(model.d.max())
    if dmax <= 0:
        raise AlbedoError("albedo texture is uniform: no contrast can reach the target")
    grid = np.linspace(0.0, 3.0, 16) / dmax
    sds = np.array([model(c) for c in grid])
    best = int(np.argmax(sds))
    if sds[best] < target_sd:
        raise AlbedoError(f"albedo_sd: got {target_sd:g}; this texture reaches at most "
                          f"{sds[best]:.4f} (expected a smaller value or another texture)")
    below = np.flatnonzero(sds[:best + 1] < target_sd)
    lo = grid[below[-1]]
    try:
        return float(brentq(lambda c: model(c) - target_sd, lo, grid[best], xtol=1e-7))
    finally:
        # scipy's brentq wraps the function in a closure that refers to itself: the lambda, and with it the
        # model's copies of the field, would live until the cyclic collector ran (a long-running camera
        # node calibrates every new stretch of wood: its memory grew by hundreds of MB between collections)
        model.release()


def _frame_windows(dark: np.ndarray, shape, max_pixels: int = 2_500_000):
    """Frame-sized windows of the field, centred across and spread along it."""
    if shape is None:
        return [dark]
    rows = min(dark.shape[0], int(shape[0]))
    cols = min(dark.shape[1], int(shape[1]))
    count = int(max(1, min(5, max_pixels // max(rows * cols, 1))))
    r0 = (dark.shape[0] - rows) // 2
    starts = np.linspace(0, dark.shape[1] - cols, count).round().astype(int)
    return [dark[r0:r0 + rows, c0:c0 + cols] for c0 in np.unique(starts)]


def make_albedo(species, u_range_mm, w_range_mm, spacing_mm: float, *, target_sd=None,
                noise_rel: float = 0.0, seed: int = 0,
                calibration_shape: tuple[int, int] | None = None) -> AlbedoField:
    """Albedo field of a species over [u_range] x [w_range] (mm), one value per ``spacing_mm``.

    ``spacing_mm`` should be the camera's pixel footprint (1 / px_per_mm), so that the
    calibration sees the statistic a pixel sees.  ``target_sd`` None: the species default.
    ``noise_rel``: relative noise the camera will add to each composite-albedo pixel.
    ``calibration_shape``: (rows, cols) of the frames the statistic will be taken on (default:
    the whole field); the field is calibrated on up to five such windows spread along it,
    because each frame is scaled by its own maximum.
    """
    tex = species_texture(species)
    target = tex.default_sd if target_sd is None else target_sd
    u0, u1 = map(float, u_range_mm)
    w0, w1 = map(float, w_range_mm)
    if not (u1 > u0 and w1 > w0 and spacing_mm > 0):
        raise AlbedoError(f"albedo grid: got u {u_range_mm}, w {w_range_mm}, spacing {spacing_mm}; "
                          "expected increasing ranges and a positive spacing")
    shape = (int(math.ceil((w1 - w0) / spacing_mm)) + 1, int(math.ceil((u1 - u0) / spacing_mm)) + 1)
    dark = darkness_map(tex, shape, spacing_mm, spacing_mm, u0, w0, seed)
    windows = _frame_windows(dark, calibration_shape)
    contrast = calibrate_contrast(windows, target, noise_rel, seed)
    values = (tex.base_albedo * _contrast(dark, contrast)).astype(np.float32)
    return AlbedoField(u0, spacing_mm, w0, spacing_mm, values, tex.name, contrast, float(target))
