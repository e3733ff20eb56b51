"""Empirical mode decomposition of a surface profile (thesis section 5.2, eq. 5.1-5.8).

The sifting is EMD-signal's (PyEMD 1.10) ``EMD``, configured explicitly rather than left at its
defaults, which do not implement the thesis' stopping rule:

* ``spline_kind="cubic"``: envelopes are cubic splines through the extrema (step 2, eq. 5.1).
* ``FIXE=0, FIXE_H=3``: the S-number criterion with S = 3 (section 5.2).  PyEMD's FIXE_H counts
  consecutive siftings (the first sifting is not counted) in which the numbers of extrema and
  zero crossings differ by at most one, and resets the count otherwise.  It does not also
  require the zero-crossing count to stay unchanged, as Huang's full S-number does; on
  cuttermark profiles the counts are stable once the extrema are clean (below), so the two
  agree here.  Without FIXE_H, PyEMD would use its Cauchy-type SD/energy tests instead.
* ``extrema_detection="simple"`` (then PyEMD ignores the x values and uses sample indices, so
  the profile must be uniformly sampled), ``nbsym=2`` mirrored extrema at each end.
* ``emd(..., max_imf=3)`` then ``get_imfs_and_residue()``: ``emd()``'s return value appends
  the residue as an extra row (and silently drops a last "IMF" with two or fewer extrema), so
  rows of that array are not all IMFs.

One change to the library, made in a subclass: extrema whose prominence is below a floor
(set from the noise level) are not extrema.  Cuttermark bottoms are nearly flat (curvature
1/R), so the envelope mean subtracted in eq. 5.2, or residual roughness, splits one bottom
into several tiny extrema; PyEMD then sifts towards a noise mode and IMF 1 stops being the
cuttermarks.  With the floor, IMF 1 is the defect-free waviness and IMF 2 the vibration, as
in section 5.2.1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PyEMD import EMD
from scipy.signal import peak_prominences

__all__ = ["EmdResult", "S_NUMBER", "ProfileEMD", "alternating_extrema", "decompose",
           "imf_amplitude_um", "oscillations_per_rev", "significant_floor"]

S_NUMBER = 3  # section 5.2: "A value of 3 is selected for the S-number"
MAX_IMFS = 3  # IMF 1 (waviness) and IMF 2 (vibration) are used; a third catches slower trends


def alternating_extrema(signal: np.ndarray, min_prominence: float):
    """Indices of maxima and minima with prominence >= ``min_prominence``, alternating.

    Runs of maxima (or minima) with no kept extremum of the other kind between them are
    merged into their most extreme member, so that maxima and minima strictly alternate.
    """
    s = np.asarray(signal, float)
    if s.size < 3:
        return np.array([], int), np.array([], int)
    d = np.diff(s)
    # plateaus: give each flat run the sign of the next non-zero step (then its first point counts)
    sign = np.sign(d)
    nz = np.flatnonzero(sign)
    if nz.size == 0:
        return np.array([], int), np.array([], int)
    fill = np.searchsorted(nz, np.arange(sign.size))
    sign = sign[nz[np.minimum(fill, nz.size - 1)]]
    change = np.flatnonzero(sign[:-1] != sign[1:]) + 1
    maxima = change[sign[change - 1] > 0]
    minima = change[sign[change - 1] < 0]
    if min_prominence > 0:
        if maxima.size:
            maxima = maxima[peak_prominences(s, maxima)[0] >= min_prominence]
        if minima.size:
            minima = minima[peak_prominences(-s, minima)[0] >= min_prominence]
    idx = np.concatenate((maxima, minima))
    kind = np.concatenate((np.ones(maxima.size, int), -np.ones(minima.size, int)))
    order = np.argsort(idx, kind="stable")
    idx, kind = idx[order], kind[order]
    keep_idx, keep_kind = [], []
    for i, k in zip(idx.tolist(), kind.tolist()):
        if keep_kind and keep_kind[-1] == k:
            if k * s[i] > k * s[keep_idx[-1]]:
                keep_idx[-1] = i
            continue
        keep_idx.append(i)
        keep_kind.append(k)
    keep_idx = np.asarray(keep_idx, int)
    keep_kind = np.asarray(keep_kind, int)
    return keep_idx[keep_kind > 0], keep_idx[keep_kind < 0]


def _zero_crossings(s: np.ndarray, deadband: float) -> np.ndarray:
    """Indices before each sign change, ignoring excursions within +-deadband of zero."""
    sign = np.where(s > deadband, 1, np.where(s < -deadband, -1, 0))
    nz = np.flatnonzero(sign)
    if nz.size < 2:
        return np.array([], int)
    changes = np.flatnonzero(sign[nz[1:]] != sign[nz[:-1]])
    return nz[changes]


class ProfileEMD(EMD):
    """PyEMD's EMD with a prominence floor on extrema and a deadband on zero crossings."""

    def __init__(self, min_prominence: float = 0.0, **kwargs):
        super().__init__(**kwargs)
        self.min_prominence = float(min_prominence)

    def find_extrema(self, T, S):
        if self.min_prominence <= 0:
            return super().find_extrema(T, S)
        maxima, minima = alternating_extrema(S, self.min_prominence)
        zeros = _zero_crossings(S, 0.25 * self.min_prominence)
        return T[maxima], S[maxima], T[minima], S[minima], zeros


def make_emd(min_prominence: float = 0.0) -> ProfileEMD:
    """The configured sifter (see the module docstring for every setting)."""
    return ProfileEMD(min_prominence, spline_kind="cubic", nbsym=2, extrema_detection="simple",
                      FIXE=0, FIXE_H=S_NUMBER, MAX_ITERATION=200)


@dataclass(frozen=True)
class EmdResult:
    imfs: np.ndarray  # (k, n): IMF 1..k, k <= MAX_IMFS
    residue: np.ndarray  # x - sum(imfs)  (eq. 5.4 with k IMFs)

    def imf(self, number: int) -> np.ndarray:
        """IMF ``number`` (1-based); zeros if the decomposition ended before it."""
        if number <= self.imfs.shape[0]:
            return self.imfs[number - 1]
        return np.zeros(self.residue.shape)


def decompose(height_um, min_prominence_um=0.0, max_imfs: int = MAX_IMFS) -> EmdResult:
    """EMD of a uniformly sampled profile (eq. 5.1-5.4).

    ``min_prominence_um`` is the extremum floor, or a sequence of floors for IMF 1, 2, ...
    (the last one repeats): roughness that survives the filter rides on the cuttermarks and
    ends up in IMF 1, so later IMFs can use a lower floor.  Each IMF is sifted by PyEMD from
    the previous residue (eq. 5.3), exactly as one ``emd()`` call would, but with its floor.
    """
    z = np.asarray(height_um, float)
    floors = np.atleast_1d(np.asarray(min_prominence_um, float))
    residue = z - z.mean()
    imfs = []
    for i in range(max_imfs):
        sifter = make_emd(float(floors[min(i, floors.size - 1)]))
        maxima, minima = alternating_extrema(residue, sifter.min_prominence)
        if maxima.size + minima.size < 3:  # a trend: no IMF left (PyEMD's own end test)
            break
        sifter.emd(residue, max_imf=1)
        found, rest = sifter.get_imfs_and_residue()
        if np.size(found) == 0:
            break
        imfs.append(np.atleast_2d(found)[0])
        residue = residue - imfs[-1]  # eq. 5.3
    stack = np.asarray(imfs) if imfs else np.zeros((0, z.size))
    return EmdResult(stack, residue + z.mean())


RELATIVE_PROMINENCE = 0.25  # peaks counted for N_p: at least a quarter of the IMF's range


def significant_floor(imf: np.ndarray, min_prominence_um: float = 0.0,
                      relative: float = RELATIVE_PROMINENCE) -> float:
    """Extremum floor for counting peaks: the absolute floor or a fraction of the IMF's range
    (its central 80 %, away from the spline end effects), whichever is larger.  Riding waves
    left by mode mixing are then not counted as oscillations."""
    imf = np.asarray(imf, float)
    cut = imf.size // 10
    core = imf[cut:imf.size - cut] if imf.size > 10 else imf
    return max(float(min_prominence_um), relative * float(np.ptp(core)) if core.size else 0.0)


def oscillations_per_rev(imf: np.ndarray, spacing_mm: float, feed_mm_s: float, rpm: float,
                         min_prominence_um: float = 0.0):
    """Oscillations per cutterhead revolution of an IMF (eq. 5.5-5.8): (d_rev, N_p).

    p_a and p_b are put at the first and last extremum of the IMF, so the measured length
    s = p_b - p_a (eq. 5.5) holds N_p = (extrema - 1) / 2 whole oscillations; t = s / v_f
    (eq. 5.6); T = 1 / omega (eq. 5.7, omega in rev/s); d_rev = T N_p / t (eq. 5.8).
    Only peaks above ``significant_floor`` count.  Returns (nan, 0) with fewer than two extrema.
    """
    maxima, minima = alternating_extrema(imf, significant_floor(imf, min_prominence_um))
    ext = np.sort(np.concatenate((maxima, minima)))
    if ext.size < 2:
        return float("nan"), 0.0
    n_p = (ext.size - 1) / 2
    s_mm = (ext[-1] - ext[0]) * spacing_mm  # eq. 5.5
    t_s = s_mm / feed_mm_s  # eq. 5.6
    period_s = 60.0 / rpm  # eq. 5.7
    return period_s * n_p / t_s, n_p  # eq. 5.8


def imf_amplitude_um(imf: np.ndarray, min_prominence_um: float = 0.0) -> float:
    """Mean half peak-to-peak of an IMF between successive extrema (section 5.2.1's reading)."""
    maxima, minima = alternating_extrema(imf, significant_floor(imf, min_prominence_um))
    ext = np.sort(np.concatenate((maxima, minima)))
    if ext.size < 2:
        return 0.0
    return float(np.mean(np.abs(np.diff(imf[ext]))) / 2)
