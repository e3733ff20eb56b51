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

Each component is a darkness map in [0, 1]; they combine as D = 1 - prod(1 - w_k D_k), which
fixes the spatial structure.  A tone curve then maps D, by rank, to a darkness delta with a
Beta(mean_dark, nu) histogram, and rho = rho_0 (1 - delta): the texture keeps its order, and
the concentration nu (solved with Brent) sets the spread so that the scaled standard deviation,
including the pixel noise the camera adds to the composite albedo (``noise_rel``), equals the
target.  (A plain contrast gain on D cannot reach Table 4.1's large spreads: a continuous
texture has too few pixels near its maximum.)  The species presets fix the texture's shape;
their ``default_sd`` is the calibration target taken from one Table 4.1 sample each.

Bound: values scaled into [0, 1] cannot have a standard deviation above 0.5 (half the pixels at
0, half at 1), so Table 4.1's ramin sample 4 (0.5234) is not reachable by any albedo field;
asking for it raises ``AlbedoError``.  Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import special
from scipy.optimize import brentq

__all__ = ["SpeciesTexture", "SPECIES", "AlbedoField", "AlbedoError", "darkness_map",
           "make_albedo", "scaled_sd", "calibrate_concentration", "species_texture"]

ALBEDO_FLOOR = 0.02  # darkest scaled albedo (a pore is dark, not black)


class AlbedoError(ValueError):
    """An albedo request that cannot be met (message: what, value, what is possible)."""


@dataclass(frozen=True)
class SpeciesTexture:
    """Shape of a species' albedo texture.  Lengths in mm on the surface; u along the grain."""

    name: str
    base_albedo: float          # rho_0 of the brightest wood
    mean_dark: float            # mean darkness of the tone curve (fraction of dark figure)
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


# Shapes are qualitative wood anatomy (diffuse-porous beech and ramin, ring-porous oak with big
# rays, softwood spruce with sharp latewood); default_sd is the first sample of each species in
# Table 4.1 (samples 1, 3, 5 and 7), the calibration target, not a result.
SPECIES = {
    "beech": SpeciesTexture("beech", 0.80, 0.15, 0.0666, 4.0, 0.30, 0.50, 0.25, 0.02, 0.3,
                            0.20, 0.02, 8.0, 3.0, 0.25, 0.06, 0.35, False,
                            1.5, 0.6, 0.12, 0.60, 0.50, 0.30, 0.04),
    "ramin": SpeciesTexture("ramin", 0.85, 0.30, 0.3346, 5.0, 0.30, 0.40, 0.30, 0.015, 0.4,
                            0.45, 0.025, 7.0, 5.0, 0.60, 0.15, 0.90, False,
                            0.3, 1.0, 0.10, 0.50, 0.50, 0.30, 0.04),
    "oak": SpeciesTexture("oak", 0.65, 0.35, 0.2723, 3.0, 0.50, 0.30, 0.50, 0.02, 0.5,
                          0.45, 0.03, 6.0, 8.0, 0.80, 0.22, 1.00, True,
                          0.5, 2.0, 0.25, 0.80, 0.40, 0.30, 0.04),
    "spruce": SpeciesTexture("spruce", 0.85, 0.30, 0.2765, 3.0, 0.25, 0.10, 0.80, 0.02, 0.4,
                             0.55, 0.03, 6.0, 0.05, 1.00, 0.10, 0.70, False,
                             0.0, 1.0, 0.10, 0.0, 0.30, 0.30, 0.04),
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
    concentration: float  # Beta concentration of the tone curve (lower = more contrast)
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


_QUANTILES = 4096


def _tone_curve(mean_dark: float, concentration: float):
    """Darkness quantiles of a Beta(mean, concentration) law at ranks (i + 0.5) / _QUANTILES."""
    a = mean_dark * concentration
    b = (1.0 - mean_dark) * concentration
    r = (np.arange(_QUANTILES) + 0.5) / _QUANTILES
    return special.betaincinv(a, b, r)


class _SdModel:
    """Scaled SD of a = 1 - delta, delta ~ Beta(mean, nu) by rank, with camera noise, for any nu."""

    def __init__(self, n_pixels: int, mean_dark: float, noise_rel: float, seed: int):
        self.n = int(n_pixels)
        self.mean_dark = float(mean_dark)
        self.noise_rel = float(noise_rel)
        rng = np.random.default_rng(seed + 7919)
        # The maximum comes from the brightest pixels plus their noise: the top ranks.
        self.k = min(self.n, 4000)
        self.top_rank = (np.arange(self.k) + 0.5) / self.n
        self.top_noise = rng.standard_normal(self.k) if noise_rel else np.zeros(self.k)

    def __call__(self, concentration: float) -> float:
        a = 1.0 - _tone_curve(self.mean_dark, concentration)
        a = np.maximum(a, ALBEDO_FLOOR)
        mean, mean2 = float(a.mean()), float((a * a).mean())
        var = max(mean2 - mean * mean, 0.0) + self.noise_rel ** 2 * mean2
        c = concentration
        top = 1.0 - special.betaincinv(self.mean_dark * c, (1.0 - self.mean_dark) * c, self.top_rank)
        peak = float(np.max(np.maximum(top, ALBEDO_FLOOR) * (1.0 + self.noise_rel * self.top_noise)))
        return math.sqrt(var * self.n / max(self.n - 1, 1)) / peak


def calibrate_concentration(n_pixels: int, mean_dark: float, target_sd: float,
                            noise_rel: float = 0.0, seed: int = 0) -> float:
    """Beta concentration nu whose tone curve gives the scaled SD ``target_sd`` (section 4.5).

    Without noise nu = m (1 - m) / sd^2 - 1 (the Beta variance); with noise it is solved.
    """
    if not (isinstance(target_sd, (int, float)) and math.isfinite(target_sd) and target_sd > 0):
        raise AlbedoError(f"albedo_sd: got {target_sd!r}; expected a finite value > 0")
    if target_sd >= 0.5:
        raise AlbedoError(f"albedo_sd: got {target_sd:g}; values scaled into [0, 1] (section 4.5) "
                          "have a standard deviation of at most 0.5")
    model = _SdModel(n_pixels, mean_dark, noise_rel, seed)
    lo, hi = 1e-3, 1e7
    if model(hi) > target_sd:
        raise AlbedoError(f"albedo_sd: got {target_sd:g}; the camera noise alone gives "
                          f"{model(hi):.4f} (expected a value above it)")
    if model(lo) < target_sd:
        raise AlbedoError(f"albedo_sd: got {target_sd:g}; a texture with mean darkness "
                          f"{mean_dark:g} reaches at most {model(lo):.4f} (expected a smaller value)")
    f = lambda lg: model(math.exp(lg)) - target_sd  # noqa: E731  (decreasing in nu)
    return float(math.exp(brentq(f, math.log(lo), math.log(hi), xtol=1e-7)))


def _ranks(dark: np.ndarray) -> np.ndarray:
    """Empirical CDF value (0..1) of every pixel of the darkness map."""
    flat = dark.ravel()
    order = np.argsort(flat, kind="stable")
    ranks = np.empty(flat.size, np.float64)
    ranks[order] = (np.arange(flat.size) + 0.5) / flat.size
    return ranks.reshape(dark.shape)


def make_albedo(species, u_range_mm, w_range_mm, spacing_mm: float, *, target_sd=None,
                noise_rel: float = 0.0, seed: int = 0,
                calibration_pixels: int | None = None) -> AlbedoField:
    """Albedo field of a species over [u_range] x [w_range] (mm), one value per ``spacing_mm``.

    ``spacing_mm`` should be the camera's pixel footprint (1 / px_per_mm), so that the
    calibration sees the statistic a pixel sees.  ``target_sd`` None: the species default.
    ``noise_rel``: relative noise the camera will add to each composite-albedo pixel.
    ``calibration_pixels``: how many pixels the statistic will be taken over (default: the
    whole field; the maximum of more pixels is higher).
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
    n_pix = dark.size if calibration_pixels is None else int(calibration_pixels)
    nu = calibrate_concentration(n_pix, tex.mean_dark, target, noise_rel, seed)
    # Tone curve: the texture keeps its spatial order (ranks), its histogram becomes Beta.
    curve = 1.0 - _tone_curve(tex.mean_dark, nu)
    r = (np.arange(_QUANTILES) + 0.5) / _QUANTILES
    scaled = np.maximum(np.interp(_ranks(dark), r, curve), ALBEDO_FLOOR)
    values = (tex.base_albedo * scaled).astype(np.float32)
    return AlbedoField(u0, spacing_mm, w0, spacing_mm, values, tex.name, nu, float(target))
