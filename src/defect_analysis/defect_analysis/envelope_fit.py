"""Vibration amplitude from the whole profile when the marks are cut away (section 5.3).

Beyond the thesis.  A vibration much larger than the marks lets a few knives cut away the others'
marks (section 5.3: at 1 mm pitch only knife 3 of four leaves marks of its own), so too few lowest
points remain for the minima fit (``marks.fit_vibration``) and the IMF's half peak-to-peak
(eq. 5.1-5.8) sees only the crests the neighbours left, which underestimates it.

The surface is the lower envelope of every pass's arc (chapter 3).  Near its lowest point pass j's
arc is the parabola b_j + (x - x_j)^2 / (2 R_e), with R_e = R (1 + v_f / (R omega))^2 (``marks.py``),
x_j = x_0 + j p at whole pitches (eq. 3.1) and b_j = c + a cos(2 pi m t_j / T) + b sin(2 pi m t_j / T)
- r_(k(j)), t_j = x_j / v_f (eq. 3.25), r the known run-outs.  The profile is fitted by least squares
in (a, b, c, x_0) from several starting phases, with a small ridge term on (a, b) so that among
amplitudes the profile cannot tell apart the smallest is taken; the amplitude is hypot(a, b).  At the
Nyquist rate (m folded to N / 2) the phase that hides a pass is not observable and no fit is made.
What limits it: the
parabola (exact to (p / R)^2 here), the 0.1 mm roughness filter rounding the cusps, and passes whose
whole arc is cut away, which constrain the fit only by not showing.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from .marks import CutterMarks

__all__ = ["fit_envelope"]

_START_PHASES = 8
_RIDGE = 0.01  # [um per sample^0.5] ridge on (a, b): sqrt(n) * 0.01 um of rms per start amplitude


def fit_envelope(x_mm, height_um, marks: CutterMarks, per_rev: float, feed_mm_s: float, rpm: float,
                 radius_mm: float, amplitude_guess_um: float, offsets_um=None,
                 nyquist: bool = False) -> tuple[float, float]:
    """(amplitude_um, rms residual_um) of the lower-envelope model of the module docstring.

    Parameters
    ----------
    x_mm, height_um : numpy.ndarray
        Uniform, filtered profile.
    marks : CutterMarks
        Its complete marks (slot 0 fixes x_0's start and the knife slots).
    per_rev : float
        Vibration rate [1/rev].
    feed_mm_s, rpm, radius_mm : float
        Cutting conditions (radius: the knives' mean).
    amplitude_guess_um : float
        Start of the fit (the IMF's amplitude).
    offsets_um : sequence of float, optional
        Per slot, how much deeper the slot's knife cuts (known effective run-out).
    nyquist : bool
        Fit at the Nyquist rate too: there the passes alternate by +-A cos(phase), so the amplitude is that
        visible part only (a lower bound), but the residual still says how well the rate explains the profile.

    Returns
    -------
    (float, float)
        Amplitude and rms residual; (nan, nan) without a complete mark.
    """
    x = np.asarray(x_mm, float)
    z = np.asarray(height_um, float)
    n, p = marks.knife_count, marks.pitch_mm
    folded = abs(per_rev - n * round(per_rev / n))
    if len(marks) == 0 or x.size < 8 or folded < 1e-9 or (abs(folded - 0.5 * n) < 1e-9 and not nyquist):
        return math.nan, math.nan
    omega = 2 * math.pi * rpm / 60.0
    r_eff_mm = radius_mm * (1 + feed_mm_s / (radius_mm * omega)) ** 2
    j = np.arange(math.floor((x[0] - marks.x_mm[0]) / p) - 1, math.ceil((x[-1] - marks.x_mm[0]) / p) + 2)
    slot = j % n
    off = np.zeros(n) if offsets_um is None else np.nan_to_num(np.asarray(offsets_um, float))
    x_nominal = marks.x_mm[0] + j * p
    phase = 2 * math.pi * per_rev * x_nominal / feed_mm_s * rpm / 60.0
    cos_p, sin_p, depth = np.cos(phase), np.sin(phase), off[slot]

    amp0 = max(float(amplitude_guess_um), 0.5)
    ridge = _RIDGE * math.sqrt(x.size) / amp0

    def residual(theta):
        a, b, c, dx = theta
        bottom = c + a * cos_p + b * sin_p - depth
        arcs = bottom[None, :] + (x[:, None] - x_nominal[None, :] - dx) ** 2 / (2 * r_eff_mm) * 1e3
        return np.concatenate((arcs.min(axis=1) - z, (ridge * a, ridge * b)))

    best = None
    for k in range(_START_PHASES):
        psi = 2 * math.pi * k / _START_PHASES
        c0 = float(np.median(marks.bottom_um)) + amp0
        start = (amp0 * math.cos(psi), amp0 * math.sin(psi), c0, 0.0)
        fit = least_squares(residual, start, bounds=([-np.inf, -np.inf, -np.inf, -0.5 * p],
                                                     [np.inf, np.inf, np.inf, 0.5 * p]),
                            x_scale=(amp0, amp0, amp0, 0.1 * p), max_nfev=200)
        if best is None or fit.cost < best.cost:
            best = fit
    a, b = best.x[:2]
    profile_residual = residual(best.x)[:-2]
    return float(math.hypot(a, b)), float(math.sqrt(profile_residual @ profile_residual / x.size))
