"""Gaussian profile filter (thesis section 5.5, eq. 5.12-5.13; ISO 16610-21, formerly ISO 11562).

The filter returns the mean line: wavelengths longer than the cut-off pass (50 % transmission
at the cut-off), roughness below it is removed.  Section 5.5 applies a 0.1 mm cut-off to remove
wood roughness before EMD and PCA, which is the default here.

End-effect policy (explicit, ISO 16610-21 section 4.3 discusses the choice):

* ``ends="discard"`` (default): the kernel is truncated at +-0.5 cut-off (ISO 16610-21's
  truncation constant c = 0.5; the Gaussian there is down to 0.4 % of its peak) and only points
  whose whole kernel lies inside the data are returned, i.e. half a cut-off is dropped at
  each end.  No value near an end is extrapolated.
* ``ends="renormalise"``: every input point is returned; near an end the kernel is cut to the
  data and its weights are rescaled to sum to one (the "moving normalisation" end correction).
  Within half a cut-off of an end the result is biased towards the interior; use it only when
  the ends matter more than that bias.

The kernel weights are normalised to sum exactly to one in both cases (the truncated discrete
sum of eq. 5.12 is 0.9997 at 10 samples per cut-off), so a constant profile passes unchanged.
Written with numpy because the formula is four lines; scipy.ndimage.gaussian_filter1d uses a
sigma/truncation convention and end modes that do not match ISO's "discard" policy.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ALPHA", "DEFAULT_CUTOFF_MM", "TRUNCATION", "FilterError", "gaussian_filter",
           "gaussian_weights", "uniform_spacing_mm"]

ALPHA = math.sqrt(math.log(2) / math.pi)  # eq. 5.13 (the thesis calls it beta): 0.4697
DEFAULT_CUTOFF_MM = 0.1  # section 5.5: removes wood roughness, keeps the cuttermarks
TRUNCATION = 0.5  # kernel half-length in cut-offs (ISO 16610-21 truncation constant)
MIN_SAMPLES_PER_CUTOFF = 5  # coarser sampling cannot represent the kernel
_SPACING_RTOL = 1e-6


class FilterError(ValueError):
    """Input the filter cannot use (non-uniform spacing, too short, bad cut-off)."""


def gaussian_weights(spacing_mm: float, cutoff_mm: float = DEFAULT_CUTOFF_MM,
                     truncation: float = TRUNCATION) -> np.ndarray:
    """Discrete kernel S_k for k = -K..K, K = floor(truncation * cutoff / spacing), summing to 1."""
    if not (math.isfinite(spacing_mm) and spacing_mm > 0):
        raise FilterError(f"spacing_mm: got {spacing_mm!r}; expected a positive finite spacing")
    if not (math.isfinite(cutoff_mm) and cutoff_mm > 0):
        raise FilterError(f"cutoff_mm: got {cutoff_mm!r}; expected a positive finite cut-off")
    if cutoff_mm < MIN_SAMPLES_PER_CUTOFF * spacing_mm:
        raise FilterError(f"cutoff_mm: {cutoff_mm:g} mm is under {MIN_SAMPLES_PER_CUTOFF} samples "
                          f"of {spacing_mm:g} mm; expected a cut-off >= "
                          f"{MIN_SAMPLES_PER_CUTOFF * spacing_mm:g} mm or finer sampling")
    half = int(math.floor(truncation * cutoff_mm / spacing_mm + 1e-9))
    k = np.arange(-half, half + 1)
    # eq. 5.12: S_k = dx / (alpha lc) * exp(-pi (k dx / (alpha lc))^2)
    weights = spacing_mm / (ALPHA * cutoff_mm) * np.exp(-math.pi * (k * spacing_mm / (ALPHA * cutoff_mm)) ** 2)
    return weights / weights.sum()


def uniform_spacing_mm(x_mm: np.ndarray) -> float:
    """The constant spacing of ``x_mm``; FilterError if it is not uniform and increasing."""
    x = np.asarray(x_mm, float)
    if x.ndim != 1 or x.size < 2:
        raise FilterError(f"x_mm: {x.size} point(s); expected a 1-D array of at least 2 points")
    steps = np.diff(x)
    spacing = float((x[-1] - x[0]) / (x.size - 1))
    if not spacing > 0 or np.abs(steps - spacing).max() > _SPACING_RTOL * max(abs(spacing), 1e-300) + 1e-12:
        bad = int(np.argmax(np.abs(steps - spacing)))
        raise FilterError(f"x_mm[{bad + 1}]: step {steps[bad]:g} mm differs from the mean spacing "
                          f"{spacing:g} mm; expected uniform increasing spacing (resample first)")
    return spacing


def gaussian_filter(x_mm, height_um, cutoff_mm: float = DEFAULT_CUTOFF_MM, *,
                    ends: str = "discard") -> tuple[np.ndarray, np.ndarray]:
    """Mean line of a uniformly sampled profile: (x_mm, filtered height_um).

    With ``ends="discard"`` the result is shorter than the input by half a cut-off at each end
    (see the module docstring); ``ends="renormalise"`` keeps every point.
    """
    x = np.asarray(x_mm, float)
    z = np.asarray(height_um, float)
    if z.shape != x.shape:
        raise FilterError(f"height_um: shape {z.shape}; expected the shape of x_mm {x.shape}")
    if not np.all(np.isfinite(z)):
        raise FilterError(f"height_um[{int(np.flatnonzero(~np.isfinite(z))[0])}]: not finite; "
                          "expected finite heights")
    spacing = uniform_spacing_mm(x)
    weights = gaussian_weights(spacing, cutoff_mm)
    half = weights.size // 2
    if ends == "discard":
        if z.size < weights.size:
            raise FilterError(f"height_um: {z.size} points; expected at least {weights.size} "
                              f"(one cut-off of {cutoff_mm:g} mm) to filter with ends discarded")
        return x[half:x.size - half].copy(), np.convolve(z, weights, mode="valid")
    if ends == "renormalise":
        window = slice(half, half + z.size)  # "full" then cut: also right when z is short
        smoothed = np.convolve(z, weights, mode="full")[window]
        coverage = np.convolve(np.ones_like(z), weights, mode="full")[window]
        return x.copy(), smoothed / coverage
    raise FilterError(f"ends: got {ends!r}; expected 'discard' or 'renormalise'")
