"""Steps 1-3 of the diagnosis of one profile (thesis chapter 5): checks, filter, EMD, PCA, marks.

``analyse_profile`` validates the profile (``DiagnosisInputError``: where, what, expected), resamples
it uniformly, removes roughness with the 0.1 mm Gaussian filter (section 5.5, eq. 5.12-5.13), then on a
grid of ``_SAMPLES_PER_PITCH`` samples per cuttermark: EMD (section 5.2) and the rate of each IMF in
oscillations per revolution (eq. 5.5-5.8), the vibration taken as the first IMF clearly slower than the
marks (IMF 2, or IMF 1 when the vibration wiped out the marks); the PCA of the envelopes (section 5.4,
nine coefficients); the cuttermarks' lowest points (``marks``) and a sinusoid of each class's rate
fitted to them.  All of it is kept in ``Analysis`` for the decision (``decision``), plots, training
and tests.  ``observable_vibration``: what N knives record of a vibration (aliasing, eq. 3.7, 3.16-3.17).

Choices: the extremum floor (``prominence_um``) is 5 sigma of the roughness the filter left (2 sigma for
IMF 2, sifted from the envelope mean), at least ``_MIN_PROMINENCE_UM``; the profile must span
``MIN_REVS`` revolutions and carry ``MIN_SAMPLES_PER_MARK`` samples per mark, with no gap wider than
half a mark (and ten samples).  Pure numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import emd as emd_mod
from .gaussian_filter import DEFAULT_CUTOFF_MM, gaussian_filter, gaussian_weights
from .marks import CutterMarks, find_marks, fit_vibration
from .pca import Envelopes, PcaError, envelopes, features, pca_2x2, pca_3x3

__all__ = ["CLASSES", "PER_REV", "VIBRATION_CLASSES", "WAVINESS_RATE_FRACTION", "Analysis", "DiagnosisInputError",
           "analyse_profile", "classify_per_rev", "observable_vibration", "vibration_imf"]

CLASSES = ("none", "once_per_rev", "twice_per_rev", "once_per_two_revs")
PER_REV = {"once_per_rev": 1.0, "twice_per_rev": 2.0, "once_per_two_revs": 0.5}
VIBRATION_CLASSES = tuple(PER_REV)
MIN_REVS = 2.0  # section 5.2.2 needs whole oscillations; once per two revolutions needs two
_LENGTH_TOLERANCE = 0.02  # a profile of exactly two revolutions spans 2 N p up to its cusps
MIN_SAMPLES_PER_MARK = 8
MAX_KNIVES = 64
_SAMPLES_PER_PITCH = 100  # analysis grid; independent of how finely the input was sampled
_MIN_PROMINENCE_UM = 0.05  # extremum floor on clean profiles (sifting artefacts are smaller)
_NOISE_PROMINENCE = 5.0  # roughness extrema left by the filter stay below 5 sigma
_IMF2_NOISE_PROMINENCE = 2.0  # IMF 2 is sifted from the envelope mean: far less roughness
WAVINESS_RATE_FRACTION = 0.6  # an IMF faster than 0.6 N per revolution is cuttermark waviness


class DiagnosisInputError(ValueError):
    """Unusable input: ``field`` (where), ``problem`` (what), ``expected``."""

    def __init__(self, field_name: str, problem: str, expected: str):
        self.field = field_name
        self.problem = problem
        self.expected = expected
        super().__init__(f"{field_name}: {problem}; expected {expected}")


@dataclass(frozen=True)
class Analysis:
    """Everything computed on the way (for plots, training and tests)."""

    x_mm: np.ndarray  # analysis grid (after the filter's discarded ends)
    height_um: np.ndarray  # filtered profile on that grid
    raw_height_um: np.ndarray  # unfiltered profile on that grid
    knives: int
    rpm: float
    feed_mm_s: float
    radius_mm: float | None
    pitch_mm: float
    revs: float  # revolutions spanned by the analysed profile
    noise_um: float  # estimated roughness left after the filter (1 sigma)
    prominence_um: float  # extremum floor used by EMD, envelopes and marks
    imfs: np.ndarray  # (k, n)
    vibration_imf: int  # 1-based IMF taken as the vibration (0: none found)
    per_rev: float  # eq. 5.8 on that IMF (nan if none)
    imf_amplitude_um: float
    envelopes: Envelopes | None
    pca2: np.ndarray | None
    pca3: np.ndarray | None
    marks: CutterMarks
    fits_um: dict  # per-rev -> (amplitude, rms residual, offsets)
    imf_rates: tuple  # per IMF: (eq. 5.8 rate, N_p, half peak-to-peak um)
    slow_sum_rate: float  # eq. 5.8 on the sum of the vibration IMF and the slower ones

    @property
    def features(self) -> np.ndarray | None:
        return None if self.pca3 is None else features(self.pca3)



# ---------------------------------------------------------------------------------------
# physics of what a profile can show


def observable_vibration(knives: int, per_rev: float, amplitude_um: float,
                         psi_rad: float) -> tuple[float, float]:
    """(rate, amplitude) of a vertical vibration as the marks record it.

    Knife k (0-based, even spacing) has its lowest point at t = (k / N + 1/4) T after knife 1
    starts cutting (eq. 3.7, 3.17), so the surface samples b(t) = A cos(2 pi m t / T + psi)
    (eq. 3.16) N times per revolution.  The recorded rate is m folded into [0, N/2]; at 0 the
    vibration is invisible, at N/2 only A |cos| of the sample phase shows.
    """
    n = int(knives)
    m = float(per_rev)
    folded = abs(m - n * round(m / n))
    if folded < 1e-9 or amplitude_um == 0:
        return 0.0, 0.0
    revs = 2 * max(1, int(round(1 / min(m % 1 or 1, 1))))  # enough to close the pattern
    t = (np.arange(n * revs) / n + 0.25)  # in revolutions
    samples = amplitude_um * np.cos(2 * math.pi * m * t + psi_rad)
    phase = 2 * math.pi * folded * t
    design = np.column_stack((np.cos(phase), np.sin(phase), np.ones_like(t)))
    coef, *_ = np.linalg.lstsq(design, samples, rcond=None)
    return folded, float(math.hypot(coef[0], coef[1]))


def classify_per_rev(per_rev: float) -> str | None:
    """Nearest vibration class on a log scale (boundaries at the geometric means)."""
    if not (math.isfinite(per_rev) and per_rev > 0):
        return None
    return min(VIBRATION_CLASSES, key=lambda c: abs(math.log(per_rev / PER_REV[c])))


# ---------------------------------------------------------------------------------------
# input checks


def _number(value, name: str, expected: str, positive: bool = True) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise DiagnosisInputError(name, f"got {value!r}", expected) from None
    if not math.isfinite(number) or (positive and number <= 0):
        raise DiagnosisInputError(name, f"got {number:g}", expected)
    return number


def _validate(x_mm, height_um, knives, rpm, feed_mm_s, radius_mm):
    if isinstance(knives, bool) or not isinstance(knives, (int, np.integer)):
        try:
            as_float = float(knives)
        except (TypeError, ValueError):
            raise DiagnosisInputError("knives", f"got {knives!r}", "a whole number of knives >= 1") from None
        if not as_float.is_integer():
            raise DiagnosisInputError("knives", f"got {knives!r}", "a whole number of knives >= 1")
        knives = int(as_float)
    knives = int(knives)
    if not 1 <= knives <= MAX_KNIVES:
        raise DiagnosisInputError("knives", f"got {knives}", f"a whole number of knives in 1..{MAX_KNIVES}")
    rpm = _number(rpm, "rpm", "a positive finite spindle speed in rpm")
    feed = _number(feed_mm_s, "feed_mm_s", "a positive finite feed speed in mm/s")
    radius = None if radius_mm is None else _number(radius_mm, "radius_mm",
                                                    "a positive finite cutter radius in mm")
    try:
        x = np.asarray(x_mm, dtype=float)
        z = np.asarray(height_um, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DiagnosisInputError("profile", f"not numeric ({exc})", "numeric x_mm and height_um") from None
    if x.ndim != 1 or z.ndim != 1 or x.size != z.size:
        raise DiagnosisInputError("profile", f"x_mm shape {x.shape}, height_um shape {z.shape}",
                                  "two 1-D arrays of the same length")
    for name, arr in (("x_mm", x), ("height_um", z)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise DiagnosisInputError(f"{name}[{bad[0]}]", f"got {arr[bad[0]]}", "finite numbers")
    if x.size < 2:
        raise DiagnosisInputError("profile", f"{x.size} point(s)", "at least two revolutions of profile")
    step = np.flatnonzero(np.diff(x) <= 0)
    if step.size:
        raise DiagnosisInputError(f"x_mm[{step[0] + 1}]", f"{x[step[0] + 1]:g} not after {x[step[0]]:g}",
                                  "strictly increasing positions")
    pitch = feed / (knives * rpm / 60.0)  # eq. 3.1
    if radius is not None and pitch >= 0.5 * radius:
        raise DiagnosisInputError("feed_mm_s", f"gives a pitch of {pitch:g} mm with {knives} knives at {rpm:g} rpm",
                                  f"a pitch below half the radius ({0.5 * radius:g} mm)")
    length = float(x[-1] - x[0])
    rev_mm = pitch * knives  # feed per revolution
    if length < MIN_REVS * rev_mm * (1 - _LENGTH_TOLERANCE):
        raise DiagnosisInputError("profile", f"{length:g} mm long = {length / rev_mm:.2f} revolutions "
                                  f"at {feed:g} mm/s and {rpm:g} rpm",
                                  f"at least {MIN_REVS:g} revolutions ({MIN_REVS * rev_mm:g} mm)")
    spacing = float(np.median(np.diff(x)))
    gap = int(np.argmax(np.diff(x)))
    if x[gap + 1] - x[gap] > max(0.5 * pitch, 10.0 * spacing):   # a hole would be bridged by interpolation
        raise DiagnosisInputError(f"x_mm[{gap + 1}]", f"{x[gap + 1] - x[gap]:g} mm after the previous sample "
                                  f"(median spacing {spacing:g} mm)",
                                  f"no gap wider than half a cuttermark ({0.5 * pitch:g} mm): one continuous profile")
    if pitch < MIN_SAMPLES_PER_MARK * spacing:
        raise DiagnosisInputError("profile", f"sample spacing {spacing:g} mm for a {pitch:g} mm pitch",
                                  f"at least {MIN_SAMPLES_PER_MARK} samples per cuttermark "
                                  "(check --knives, --rpm and --feed-mm-s)")
    return x, z, knives, rpm, feed, radius, pitch


# ---------------------------------------------------------------------------------------
# analysis


def _uniform(x: np.ndarray, z: np.ndarray, spacing: float):
    count = int(math.floor((x[-1] - x[0]) / spacing + 1e-9)) + 1
    grid = x[0] + spacing * np.arange(count)
    return grid, np.interp(grid, x, z)


def _filtered(x, z, cutoff_mm):
    """Resample to a grid fine enough for the cut-off, filter, report the roughness removed."""
    steps = np.diff(x)
    native = float(np.median(steps))
    fine = min(native, cutoff_mm / 10)
    if np.allclose(steps, native, rtol=1e-6, atol=1e-12) and native <= cutoff_mm / 5:
        gx, gz = x, z  # already uniform and fine enough: filter as measured
        fine = native
    else:
        gx, gz = _uniform(x, z, fine)
    fx, fz = gaussian_filter(gx, gz, cutoff_mm)
    half = (gx.size - fx.size) // 2
    rough = gz[half:half + fx.size] - fz
    # the filter passes white roughness with gain sqrt(sum w^2); the MAD is robust to cusps
    gain = float(np.sqrt((gaussian_weights(fine, cutoff_mm) ** 2).sum()))
    sigma = 1.4826 * float(np.median(np.abs(rough - np.median(rough))))
    return fx, fz, gx, gz, sigma * gain


def analyse_profile(x_mm, height_um, knives, rpm, feed_mm_s, radius_mm=None, *,
                    cutoff_mm: float | None = DEFAULT_CUTOFF_MM, noise_um: float = 0.0) -> Analysis:
    """Steps 1-4 of the module docstring; raises DiagnosisInputError for unusable input.

    ``noise_um`` is the roughness left in an already filtered profile (``cutoff_mm`` None).
    """
    x, z, knives, rpm, feed, radius, pitch = _validate(x_mm, height_um, knives, rpm, feed_mm_s, radius_mm)
    if cutoff_mm is None:
        fx, fz, noise = x, z, float(noise_um)
        raw_x, raw_z = x, z
    else:
        cutoff_mm = _number(cutoff_mm, "cutoff_mm", "a positive finite cut-off in mm")
        if cutoff_mm > 0.5 * pitch:
            raise DiagnosisInputError("cutoff_mm", f"{cutoff_mm:g} mm for a {pitch:g} mm pitch",
                                      "a cut-off below half the pitch (it would remove the cuttermarks)")
        fx, fz, raw_x, raw_z, noise = _filtered(x, z, cutoff_mm)
    spacing = pitch / _SAMPLES_PER_PITCH
    gx, gz = _uniform(fx, fz, spacing)
    graw = np.interp(gx, raw_x, raw_z)
    prominence = max(_MIN_PROMINENCE_UM, _NOISE_PROMINENCE * noise)
    revs = (gx[-1] - gx[0]) / (pitch * knives)

    # EMD (section 5.2)
    floors = (prominence, max(_MIN_PROMINENCE_UM, _IMF2_NOISE_PROMINENCE * noise))
    result = emd_mod.decompose(gz, floors)
    rates = []
    for i in range(result.imfs.shape[0]):
        floor = floors[min(i, 1)]
        rate, n_p = emd_mod.oscillations_per_rev(result.imfs[i], spacing, feed, rpm, floor)
        rates.append((rate, n_p, emd_mod.imf_amplitude_um(result.imfs[i], floor)))
    vib_imf = vibration_imf(rates, knives)
    slow_rate = float("nan")
    if vib_imf and vib_imf < result.imfs.shape[0]:
        # mode mixing can split the vibration over the slower IMFs: their sum is the vibration
        slow = result.imfs[vib_imf - 1:].sum(axis=0)
        slow_rate = emd_mod.oscillations_per_rev(slow, spacing, feed, rpm, floors[1])[0]
    per_rev, imf_amp = (rates[vib_imf - 1][0], rates[vib_imf - 1][2]) if vib_imf else (float("nan"), 0.0)

    # PCA (section 5.4)
    env = p2 = p3 = None
    try:
        env = envelopes(gx, gz, prominence)
        p2, p3 = pca_2x2(env), pca_3x3(env)
    except PcaError:
        pass

    marks = find_marks(gx, gz, knives, pitch, prominence)
    fits = {m: fit_vibration(marks, m, feed, rpm) for m in sorted(PER_REV.values())}
    return Analysis(gx, gz, graw, knives, rpm, feed, radius, pitch, float(revs), noise, prominence,
                    result.imfs, vib_imf, per_rev, imf_amp, env, p2, p3, marks, fits, tuple(rates), float(slow_rate))


def vibration_imf(rates, knives: int, wanted: str | None = None) -> int:
    """1-based IMF taken as the vibration: the first slower than the marks (0: none).

    With ``wanted``, the first such IMF whose rate falls in that class, if any.
    """
    slow = [i + 1 for i, (rate, n_p, _) in enumerate(rates)
            if math.isfinite(rate) and rate < WAVINESS_RATE_FRACTION * knives and n_p >= 0.5]
    if wanted is not None:
        for i in slow:
            if classify_per_rev(rates[i - 1][0]) == wanted:
                return i
    return slow[0] if slow else 0
