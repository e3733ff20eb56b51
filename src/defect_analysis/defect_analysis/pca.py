"""Principal component analysis of the profile envelopes (thesis section 5.4, eq. 5.9).

Envelopes (section 5.4.1 steps 1-2): the profile is mean-centred, its cuttermark-scale extrema
are found (maxima and minima alternate between successive zero crossings of each mark's
flanks; extrema below a prominence floor, i.e. residual roughness, are ignored) and joined by
cubic splines; all envelopes are evaluated on the stretch covered by both kinds of extrema,
so nothing is extrapolated.  The mean envelope is (upper + lower) / 2 (Figure 5.21).

What the geometry gives (checked in the tests, derived here so that nobody tunes to digits):
the lowest points of the marks sample the vibration at N points per revolution and a cusp
lies half-way between two lowest points, so for vibrations small against the mark height the
upper envelope is the lower one scaled by c = cos(pi * m / N) (m oscillations per
revolution).  The 2x2 first principal component is then (|c|, 1) / sqrt(1 + c^2):
0.577/0.816 for once per revolution on four knives, 0/1 for twice (Table 5.4's "0, 1"),
0.679/0.734 for once per two revolutions, 0.689/0.725 and 0.703/0.712 for once per
revolution and once per two revolutions on ten knives (Tables 5.8-5.9: hence they cannot be
told apart).  The coefficients depend on m/N only: they are per knife count, which is why the
classifier keeps one network per knife count.  In the 3x3 analysis the mean envelope is a
linear combination of the other two, so one eigenvalue is zero and its eigenvector is always
(1, 1, 2)/sqrt(6) in absolute value: three of the nine inputs are constant by construction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from .emd import alternating_extrema

__all__ = ["Envelopes", "PcaError", "envelopes", "features", "principal_components",
           "pca_2x2", "pca_3x3"]


class PcaError(ValueError):
    """The profile has too few extrema for envelopes."""


@dataclass(frozen=True)
class Envelopes:
    x_mm: np.ndarray  # where all three envelopes are defined
    upper_um: np.ndarray  # heights relative to the profile mean
    lower_um: np.ndarray
    mean_um: np.ndarray
    maxima_x_mm: np.ndarray
    minima_x_mm: np.ndarray


def envelopes(x_mm, height_um, min_prominence_um: float = 0.0) -> Envelopes:
    """Upper, lower and mean envelopes of a uniformly sampled profile (section 5.4.1)."""
    x = np.asarray(x_mm, float)
    z = np.asarray(height_um, float)
    z = z - z.mean()
    maxima, minima = alternating_extrema(z, min_prominence_um)
    if maxima.size < 2 or minima.size < 2:
        raise PcaError(f"profile: {maxima.size} maxima and {minima.size} minima; "
                       "expected at least two of each for envelopes")
    lo = max(x[maxima[0]], x[minima[0]])
    hi = min(x[maxima[-1]], x[minima[-1]])
    inside = (x >= lo) & (x <= hi)
    if np.count_nonzero(inside) < 3:
        raise PcaError("profile: maxima and minima do not overlap; expected interleaved extrema")
    xs = x[inside]
    upper = CubicSpline(x[maxima], z[maxima])(xs)  # step 2: cubic spline through the maxima
    lower = CubicSpline(x[minima], z[minima])(xs)
    return Envelopes(xs, upper, lower, 0.5 * (upper + lower), x[maxima], x[minima])


def principal_components(columns: np.ndarray):
    """(|eigenvectors| as columns in decreasing eigenvalue order, eigenvalues) of the covariance.

    Mean centring is eq. 5.9a/5.9b; the eigenvectors of the covariance matrix are the
    principal components (section 5.4.1 steps 5-6, MATLAB ``princomp``).
    """
    data = np.asarray(columns, float)
    centred = data - data.mean(axis=0)  # eq. 5.9
    cov = centred.T @ centred / max(data.shape[0] - 1, 1)
    values, vectors = np.linalg.eigh(cov)
    order = np.argsort(values, kind="stable")[::-1]
    return np.abs(vectors[:, order]), values[order]


def pca_2x2(env: Envelopes) -> np.ndarray:
    """|principal components| of (upper, lower): the thesis' Tables 5.2-5.9 print column 1."""
    return principal_components(np.column_stack((env.upper_um, env.lower_um)))[0]


def pca_3x3(env: Envelopes) -> np.ndarray:
    """|principal components| of (upper, lower, mean): the nine network inputs (section 5.4.3)."""
    return principal_components(np.column_stack((env.upper_um, env.lower_um, env.mean_um)))[0]


def features(pca3: np.ndarray) -> np.ndarray:
    """The nine inputs in a fixed order: the 3x3 matrix column by column (PC 1 first)."""
    return np.asarray(pca3, float).reshape(3, 3).T.reshape(9)
