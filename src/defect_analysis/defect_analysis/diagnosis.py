"""Vibration-defect diagnosis of one measured profile: filter -> EMD -> PCA -> network.

Pipeline (thesis chapter 5):

1. Validate (``DiagnosisInputError``), resample uniformly, remove roughness with the 0.1 mm
   Gaussian filter (section 5.5, eq. 5.12-5.13).
2. EMD (section 5.2): the vibration is the first IMF whose rate (eq. 5.5-5.8) is clearly below the
   mark rate (IMF 2, or IMF 1 when the vibration wiped out the marks); ``per_rev`` is that rate.
3. PCA of the envelopes (section 5.4) -> nine coefficients -> the competitive network for this knife
   count (section 5.4.3) votes for a class.
4. Beyond the thesis: a sinusoid of each candidate rate fitted to the marks' lowest points
   (``marks.py``) gives the amplitude (section 5.6: PCA gives none) and decides where the network
   and the EMD rate disagree (lower confidence, a note); below the detection threshold it is "none".
   Where the marks are cut away (section 5.3) the lower-envelope fit (``envelope_fit.py``) gives it.
5. Conditioning (``conditioning.py``): with the knives' known effective run-outs, each mark is raised
   by its knife's and steps 1-4 run on what is left.  The detection limit of each rate is then what the
   run-outs' stated error can leave on the fit (worst case) plus 4 standard errors of the fit (the
   camera's height noise); below it, "none".  The probes' once-per-rev amplitude, when given, is compared
   with the surface's (a gross disagreement is a note); where they contradict the diagnosis the raw
   score drops one agreement tier (the probes are a further witness).
6. Confidence: the vote agreement (raw) mapped by the isotonic calibration fitted on held-out
   records (``calibration.py``, ``models/confidence_v1.json``).

A profile samples the cutterhead once per knife pass, so some vibrations are aliased or look like
run-out (``observable_vibration``). The limits, and the pipeline step by step:
``docs/diagnosis.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import calibration as calib
from . import conditioning as cond
from . import emd as emd_mod
from .competitive import NetworkBank
from .envelope_fit import fit_envelope
from .gaussian_filter import DEFAULT_CUTOFF_MM, gaussian_filter, gaussian_weights
from .marks import (CutterMarks, find_marks, fit_vibration, runouts_from_minima_um, runouts_from_widths_um,
                    visible_slots)
from .pca import Envelopes, PcaError, envelopes, features, pca_2x2, pca_3x3

__all__ = ["CLASSES", "PER_REV", "DEFAULT_MODEL_PATH", "Analysis", "Diagnosis", "decide",
           "DiagnosisInputError", "analyse_profile", "classify_per_rev", "detection_limit_um", "diagnose",
           "load_model", "observable_vibration"]

CLASSES = ("none", "once_per_rev", "twice_per_rev", "once_per_two_revs")
PER_REV = {"once_per_rev": 1.0, "twice_per_rev": 2.0, "once_per_two_revs": 0.5}
VIBRATION_CLASSES = tuple(PER_REV)
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "competitive_v1.json"
DETECTION_THRESHOLD_UM = 0.5  # smallest vibration amplitude reported as a defect
RAW_TIERS = (0.45, 0.6, 0.7, 0.9)  # raw scores of decide(): one, "none" above half the threshold, two, three votes
MIN_REVS = 2.0  # section 5.2.2 needs whole oscillations; once per two revolutions needs two
_LENGTH_TOLERANCE = 0.02  # a profile of exactly two revolutions spans 2 N p up to its cusps
MIN_SAMPLES_PER_MARK = 8
MAX_KNIVES = 64
_SAMPLES_PER_PITCH = 100  # analysis grid; independent of how finely the input was sampled
_MIN_PROMINENCE_UM = 0.05  # extremum floor on clean profiles (sifting artefacts are smaller)
_NOISE_PROMINENCE = 5.0  # roughness extrema left by the filter stay below 5 sigma
_IMF2_NOISE_PROMINENCE = 2.0  # IMF 2 is sifted from the envelope mean: far less roughness
_EMD_NOISE_FACTOR = 6.0  # an IMF this many roughness sigmas high is not roughness
_WAVINESS_RATE_FRACTION = 0.6  # an IMF faster than 0.6 N per revolution is cuttermark waviness
_ENVELOPE_MAX_GAIN = 6.0  # a lower-envelope amplitude beyond 6x the IMF's half peak-to-peak is not believed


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


@dataclass(frozen=True)
class Diagnosis:
    vibration_class: str  # one of CLASSES
    per_rev: float  # oscillations per revolution measured by EMD (eq. 5.8); nan for "none"
    amplitude_um: float  # fitted vibration amplitude (0 for "none")
    pca: list  # 3x3 absolute principal components (columns = PCs), or [] if unavailable
    runouts_um: list  # per knife, from the mark minima (None: knife leaves no mark)
    runouts_from_widths_um: list | None  # per knife, from mark widths (needs radius_mm)
    confidence: float  # 0..1
    network_class: str | None  # the competitive network's vote (None: no network)
    notes: tuple[str, ...]
    analysis: Analysis = field(repr=False, compare=False)
    raw_confidence: float = math.nan  # vote agreement before calibration
    surface_amplitude_um: float = math.nan  # once per revolution, as the (conditioned) surface shows it
    removed_offset_um: tuple = ()  # per slot, the known mark deepening removed (+ = deeper); () = none
    detection_limit_um: float = DETECTION_THRESHOLD_UM  # of the class' rate (once per rev for "none")

    def to_json_dict(self) -> dict:
        """The CLI's --json document (NaN written as null)."""
        per_rev = None if not math.isfinite(self.per_rev) else round(self.per_rev, 4)
        return {"vibration": {"class": self.vibration_class, "per_rev": per_rev,
                              "amplitude_um": round(self.amplitude_um, 4)},
                "pca": [[round(float(v), 6) for v in row] for row in self.pca],
                "runouts_um": list(self.runouts_um),
                "runouts_from_widths_um": self.runouts_from_widths_um,
                "confidence": round(self.confidence, 3),
                "raw_confidence": None if not math.isfinite(self.raw_confidence) else round(self.raw_confidence, 3),
                "surface_amplitude_um": (None if not math.isfinite(self.surface_amplitude_um)
                                         else round(self.surface_amplitude_um, 4)),
                "removed_offset_um": [round(float(v), 4) for v in self.removed_offset_um],
                "detection_limit_um": round(self.detection_limit_um, 4),
                "network_class": self.network_class,
                "knives_leaving_marks": visible_slots(self.analysis.marks),
                "notes": list(self.notes)}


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
    vib_imf = _vibration_imf(rates, knives)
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


def _vibration_imf(rates, knives: int, wanted: str | None = None) -> int:
    """1-based IMF taken as the vibration: the first slower than the marks (0: none).

    With ``wanted``, the first such IMF whose rate falls in that class, if any.
    """
    slow = [i + 1 for i, (rate, n_p, _) in enumerate(rates)
            if math.isfinite(rate) and rate < _WAVINESS_RATE_FRACTION * knives and n_p >= 0.5]
    if wanted is not None:
        for i in slow:
            if classify_per_rev(rates[i - 1][0]) == wanted:
                return i
    return slow[0] if slow else 0


@lru_cache(maxsize=4)
def _cached_model(path: str, mtime: float) -> NetworkBank:
    return NetworkBank.load(path)


def load_model(path=None) -> NetworkBank:
    """The trained network bank (default: the packaged models/competitive_v1.json)."""
    path = Path(path) if path is not None else DEFAULT_MODEL_PATH
    try:
        mtime = path.stat().st_mtime
    except OSError as exc:
        raise FileNotFoundError(f"{path}: {exc.strerror}; expected a model file "
                                "(python -m defect_analysis.training regenerates it)") from None
    return _cached_model(str(path), mtime)


def diagnose(x_mm, height_um, knives, rpm, feed_mm_s, radius_mm=None, *,
             cutoff_mm: float | None = DEFAULT_CUTOFF_MM, model: NetworkBank | None = None,
             knife_runouts_um=None, knife_of_slot=None, conditioned_on: str = "",
             probe_amplitude_um: float = math.nan, calibration="packaged", runout_error_um: float = 0.0,
             runout_reference_knife: int | None = None) -> Diagnosis:
    """Diagnose one profile (x_mm ascending, height_um up) cut with ``knives`` at ``rpm``, ``feed_mm_s``.

    Parameters
    ----------
    x_mm, height_um : array_like
        The profile [mm], [um, up].
    knives : int
    rpm, feed_mm_s : float
    radius_mm : float, optional
        The knives' mean cutting radius; needed for widths and the lower-envelope amplitude.
    cutoff_mm : float or None
        Roughness filter cut-off; None for already filtered or simulated profiles.
    model : NetworkBank, optional
        Defaults to the packaged network bank.
    knife_runouts_um : sequence of float, optional
        Per knife (0-based), the known effective run-out (``conditioning.effective_runouts_um``,
        + = the knife's marks deeper); None: not known, the diagnosis says so.
    knife_of_slot : sequence of int or callable, optional
        The knife of each mark slot, or a function of the profile's ``CutterMarks`` giving it (or None)
        (``conditioning.knife_of_slot``); None: the cyclic order the run-outs fit best.
    conditioned_on : str
        What the run-outs are (for the note), e.g. "RunoutReference revision 3, uncompensated".
    probe_amplitude_um : float
        The probes' once-per-rev amplitude; NaN = none.
    calibration : Calibration, "packaged" or None
        Confidence calibration (None: the raw vote agreement is the confidence).
    runout_error_um : float
        Bound of each knife's error in the run-outs removed [um] (the dial gauge's setting error plus half a
        graduation); it sets the detection limit (``conditioning.runout_error_amplitude_um``); 0 = exact.
    runout_reference_knife : int, optional
        The knife those run-outs are relative to (its error is 0 by definition); None: every knife errs.

    Returns
    -------
    Diagnosis
    """
    analysis = analyse_profile(x_mm, height_um, knives, rpm, feed_mm_s, radius_mm, cutoff_mm=cutoff_mm)
    bank = load_model() if model is None else model
    if calibration == "packaged":
        calibration = calib.load_packaged()
    pre_notes, removed, gauge = [], (), {}
    raw_runouts = runouts_from_minima_um(analysis.marks)
    final = analysis
    if knife_runouts_um is None:
        pre_notes.append("knife run-outs not known (no RunoutReference): a knife's run-out and an "
                         "integer-per-revolution vibration look alike")
    elif len(analysis.marks):
        eff = np.asarray(knife_runouts_um, float)
        if eff.size != analysis.knives:
            raise DiagnosisInputError("knife_runouts_um", f"{eff.size} run-outs for {analysis.knives} knives",
                                      "one per knife")
        order = knife_of_slot(analysis.marks) if callable(knife_of_slot) else knife_of_slot
        if order is None:
            order, _ = cond.best_cyclic_knives(analysis.marks, eff)
            how = "knife order: the cyclic one the run-outs fit best (no mark-to-knife map)"
        else:
            order, how = np.asarray(order, int), "knife of each mark from the measured marks"
        offsets = eff[order] - np.nanmin(eff)
        if analysis.radius_mm is not None:
            lifted = cond.rebuild_marks_um(analysis.x_mm, analysis.marks, offsets, analysis.radius_mm,
                                           analysis.feed_mm_s, analysis.rpm)
        else:
            lifted = cond.raise_marks_um(analysis.x_mm, analysis.height_um, analysis.marks, offsets)
        final = analyse_profile(analysis.x_mm, lifted, analysis.knives, analysis.rpm, analysis.feed_mm_s,
                                analysis.radius_mm, cutoff_mm=None, noise_um=analysis.noise_um)
        removed = tuple(float(v) for v in offsets)
        pre_notes.append(f"known run-outs removed ({conditioned_on or 'given'}; {how}): "
                         + ", ".join(f"{v:.2f}" for v in offsets) + " um per mark slot")
        error_um = float(runout_error_um) if runout_error_um is not None else 0.0
        if not (math.isfinite(error_um) and error_um >= 0):
            raise DiagnosisInputError("runout_error_um", f"got {runout_error_um!r}", "a bound >= 0 um")
        final_order = cond.knife_of_slot(final.marks, analysis.marks.x_mm, order[analysis.marks.slot]) \
            if len(final.marks) else None
        if error_um > 0 and final_order is not None:
            gauge = {m: cond.runout_error_amplitude_um(final.marks, final_order, m, final.feed_mm_s, final.rpm,
                                                       error_um, runout_reference_knife) for m in PER_REV.values()}
            pre_notes.append(f"run-outs known to +-{error_um:g} um per knife: their errors can leave up to "
                             f"{gauge[1.0]:.2f} um once per revolution on the marks (worst case)")
        elif error_um == 0:
            pre_notes.append("the run-outs' error is not stated: the detection limit takes them as exact")
    d = decide(final, bank, runouts_known=bool(removed), gauge_um=gauge)
    if removed and analysis.radius_mm is not None and visible_slots(final.marks) < 3:
        d = _envelope_decision(d, analysis, final, np.asarray(removed), gauge, pre_notes, float(probe_amplitude_um))
    if removed and visible_slots(final.marks) < 3 and d.vibration_class in ("once_per_rev", "twice_per_rev"):
        pre_notes.append(f"only {visible_slots(final.marks)} knives leave marks: their levels (one per knife) do "
                         "not fix an integer-per-revolution vibration's amplitude and phase (three unknowns); "
                         "the probes' estimate is the better one")
    surface_um = d.surface_amplitude_um
    probe_um = float(probe_amplitude_um)
    limit_1 = d.detection_limit_um if d.vibration_class in ("none", "once_per_rev") else \
        _limit(final.fits_um, final.marks, 1.0, gauge)
    probe_note = cond.compare_amplitudes(surface_um, probe_um, limit_um=limit_1)
    notes = list(pre_notes) + list(d.notes)
    if math.isfinite(probe_um):
        notes.append(f"probes: {probe_um:.2f} um once per revolution, "
                     f"surface {surface_um:.2f} um (cutterhead)")
    if probe_note:
        notes.append(probe_note)
    raw = d.raw_confidence
    if cond.probe_contradicts(d.vibration_class, d.amplitude_um, probe_um, limit_1):
        raw = max((t for t in RAW_TIERS if t < raw - 1e-9), default=raw)
        notes.append(f"the probes ({probe_um:.2f} um) contradict the diagnosis: raw confidence one agreement "
                     f"tier lower ({d.raw_confidence:.3g} -> {raw:.3g})")
    confidence = raw if calibration is None else calibration.apply(raw)
    runouts = raw_runouts if removed else d.runouts_um   # with run-outs removed: as the marks show them
    return Diagnosis(d.vibration_class, d.per_rev, d.amplitude_um, d.pca, runouts, d.runouts_from_widths_um,
                     float(round(confidence, 3)), d.network_class, tuple(notes), final,
                     raw_confidence=float(raw), surface_amplitude_um=surface_um, removed_offset_um=removed,
                     detection_limit_um=d.detection_limit_um)


def _envelope_decision(d: Diagnosis, analysis: Analysis, final: Analysis, offsets_um, gauge: dict,
                       notes: list, probe_um: float = math.nan) -> Diagnosis:
    """With known run-outs but fewer than three knives leaving marks: the class and amplitude from the
    lower-envelope fit (``envelope_fit.py``) of the measured profile with every pass at its knife's known
    run-out, so the passes cut away count too (they must stay above the envelope).  The rate whose fit
    leaves at most half the rms residual of every other fitted rate is taken, if its amplitude reaches the
    detection limit; otherwise ``d`` stands.  At the Nyquist rate the fitted amplitude is the visible part
    A |cos(phase)| only (``fit_envelope(nyquist=True)``).

    Confidence: the fit is one witness, and with two knives' marks the rates overlap (on four knives a
    once-per-rev sinusoid also places two levels and the hidden passes' bounds), so its raw score is the
    lowest tier unless the probes see the same once-per-rev amplitude (within ``DISAGREEMENT_RATIO``): then
    two witnesses agree, the "two of three" tier."""
    guess = max(d.amplitude_um, d.surface_amplitude_um if math.isfinite(d.surface_amplitude_um) else 0.0, 1.0)
    fits = {}
    for c in VIBRATION_CLASSES:
        amp, rms = fit_envelope(analysis.x_mm, analysis.height_um, analysis.marks, PER_REV[c], analysis.feed_mm_s,
                                analysis.rpm, analysis.radius_mm, guess, offsets_um=offsets_um, nyquist=True)
        if math.isfinite(amp) and math.isfinite(rms):
            fits[c] = (amp, rms)
    if len(fits) < 2:
        return d
    ranked = sorted(fits, key=lambda c: fits[c][1])
    best, second = ranked[0], ranked[1]
    amp, rms = fits[best]
    limit = _limit(final.fits_um, final.marks, PER_REV[best], gauge)
    text = ", ".join(f"{c} {fits[c][0]:.2f} um (rms {fits[c][1]:.2f})" for c in ranked)
    if rms > 0.5 * fits[second][1] or amp < limit:
        notes.append(f"lower-envelope fits with the known run-outs ({text}) do not single out a rate above the "
                     f"detection limit ({limit:.2f} um): the marks' diagnosis stands")
        return d
    nyq = abs(PER_REV[best] - 0.5 * analysis.knives) < 1e-9
    notes.append(f"class and amplitude from the lower-envelope fit of the profile with the known run-outs ({text}): "
                 "it uses the passes cut away as well; the passes cut away only bound the amplitude from below"
                 + ("; at the Nyquist rate the amplitude is the visible A|cos(phase)|" if nyq else ""))
    agree = (best == "once_per_rev" and math.isfinite(probe_um) and probe_um >= cond.PROBE_DETECTION_UM
             and cond.compare_amplitudes(amp, probe_um) is None)
    raw = RAW_TIERS[2] if agree else RAW_TIERS[0]
    return replace(d, vibration_class=best, per_rev=PER_REV[best], amplitude_um=float(amp),
                   surface_amplitude_um=float(amp) if best == "once_per_rev" else d.surface_amplitude_um,
                   raw_confidence=raw, confidence=raw, detection_limit_um=float(limit))


def detection_limit_um(fit, count: int, gauge_um: float = 0.0, scatter_rms_um: float | None = None) -> float:
    """Smallest amplitude [um] of a sinusoid fit called a vibration: the detection threshold, or what the
    run-outs' errors can leave (``gauge_um``) plus 4 standard errors of the fit (rms sqrt(2 / n): the
    lowest points' scatter, the camera's height noise and roughness), whichever is larger.

    ``scatter_rms_um`` replaces the fit's residual rms: with the run-outs' errors bounded by ``gauge_um``,
    an integer rate's residual between the knives' levels is theirs, and the scatter of each knife's
    lowest points about its own level (``within_knife_rms_um``) is the camera's."""
    _, rms, _ = fit
    rms = rms if scatter_rms_um is None else scatter_rms_um
    scatter = 4.0 * rms * math.sqrt(2.0 / max(count, 1)) if math.isfinite(rms) else 0.0
    return max(DETECTION_THRESHOLD_UM, float(gauge_um) + scatter)


def within_knife_rms_um(marks: CutterMarks) -> float:
    """Rms [um] of the lowest points about their slot's mean (degrees of freedom: marks - slots); NaN if none."""
    if len(marks) == 0:
        return math.nan
    slots, inverse = np.unique(marks.slot, return_inverse=True)
    dof = len(marks) - slots.size
    if dof < 1:
        return math.nan
    means = np.bincount(inverse, marks.bottom_um) / np.bincount(inverse)
    left = marks.bottom_um - means[inverse]
    return float(math.sqrt(left @ left / dof))


def _limit(fits, marks: CutterMarks, rate: float, gauge: dict) -> float:
    """``detection_limit_um`` of one rate given the run-outs' error amplitudes ``gauge`` (rate -> um)."""
    g = gauge.get(rate, 0.0)
    scatter = within_knife_rms_um(marks) if g > 0 and abs(rate - round(rate)) < 1e-9 else None
    return detection_limit_um(fits[rate], len(marks), g, scatter)


def _significant(fit, count: int, limit_um: float) -> bool:
    """Amplitude >= the detection limit (with too few marks for a residual: >= 4 marks as well)."""
    amplitude, rms, _ = fit
    if not math.isfinite(rms) and count < 4:
        return False
    return amplitude >= limit_um


def decide(a: Analysis, bank: NetworkBank, runouts_known: bool = False, gauge_um: dict | None = None) -> Diagnosis:
    """Three votes -- network (PCA), EMD rate, mark-minima fit; the fit breaks ties (uncalibrated).

    ``gauge_um``: per rate, what the removed run-outs' errors can leave on the fit (raises its detection limit).
    """
    gauge = gauge_um or {}
    notes: list[str] = []
    n = a.knives
    fits = a.fits_um
    net = bank.network(n)
    net_class = None
    net_margin = 0.0
    if net is not None and a.pca3 is not None:
        classes, dist = net.class_distances(features(a.pca3))
        d = {c: float(dist[0, classes.index(c)]) for c in classes if c in PER_REV}
        if d:
            ranked = sorted(d, key=d.get)
            net_class = ranked[0]
            if len(ranked) > 1:
                net_margin = (d[ranked[1]] - d[ranked[0]]) / max(d[ranked[1]], 1e-12)
    elif net is None:
        notes.append(f"no competitive network for {n} knives (trained for {bank.knife_counts}); "
                     "class from the EMD rate and the mark-minima fit")
    emd_class = classify_per_rev(a.per_rev)
    visible = {c: fits[PER_REV[c]] for c in PER_REV if fits[PER_REV[c]][0] > 0}
    fit_class = min(visible, key=lambda c: visible[c][1]) if visible else None
    detected = [c for c in visible if _significant(visible[c], len(a.marks), _limit(fits, a.marks, PER_REV[c], gauge))]
    # A vibration much larger than the marks cuts most of them away (section 5.3): too few
    # lowest points remain for the fit, but the EMD still sees it (IMF 1 or 2 slower than the
    # marks).  Then the EMD amplitude stands in.
    # The vibration then dominates the profile: take the largest of the slow IMFs.
    slow = [i for i, (rate, n_p, _) in enumerate(a.imf_rates)
            if math.isfinite(rate) and rate < _WAVINESS_RATE_FRACTION * n and n_p >= 0.5]
    big = max(slow, key=lambda i: a.imf_rates[i][2]) if slow else None
    # Not after known run-outs are removed: the rebuilt profile lacks the passes cut away, so its cusps carry
    # their gaps (a once-per-rev pattern of the knife order); the lower-envelope fit with the run-outs models
    # them instead (``diagnose``).
    from_imf = (not runouts_known and not detected and big is not None
                and classify_per_rev(a.imf_rates[big][0]) is not None
                and a.imf_rates[big][2] >= max(DETECTION_THRESHOLD_UM, _EMD_NOISE_FACTOR * a.noise_um,
                                               gauge.get(PER_REV[classify_per_rev(a.imf_rates[big][0])], 0.0))
                and visible_slots(a.marks) < n)
    if from_imf:  # the PCA of a profile without its marks says nothing either: EMD decides
        emd_class = classify_per_rev(a.imf_rates[big][0])
        detected = [emd_class]
        fit_class = None
        net_class_vote = None
    else:
        net_class_vote = net_class

    if not detected:
        vib_class = "none"
        best = max((f[0] for f in fits.values()), default=0.0)
        confidence = 0.9 if best < 0.5 * DETECTION_THRESHOLD_UM else 0.6
        limit = _limit(fits, a.marks, 1.0, gauge)
        if gauge.get(1.0, 0.0) > 0:
            notes.append(f"no significant vibration in the mark minima (largest fitted amplitude {best:.2g} um; "
                         f"detection limit {limit:.2f} um once per revolution: {gauge[1.0]:.2f} um the run-outs' "
                         f"errors can leave, plus 4 standard errors of the fit)")
        else:
            notes.append(f"no significant vibration in the mark minima (largest fitted amplitude "
                         f"{best:.2g} um; threshold {DETECTION_THRESHOLD_UM:g} um and 4 standard errors)")
    else:
        votes = [c for c in (net_class_vote, emd_class, fit_class) if c is not None]
        counts = {c: votes.count(c) for c in set(votes)}
        top = max(counts.values())
        leaders = [c for c in counts if counts[c] == top]
        if len(leaders) == 1:
            vib_class = leaders[0]
        else:
            vib_class = fit_class if fit_class in leaders else leaders[0]
        agree = counts.get(vib_class, 0)
        confidence = {3: 0.9, 2: 0.7}.get(agree, 0.45)
        if agree == 3:
            confidence += 0.1 * min(1.0, 2 * net_margin)
        if agree < len(votes):
            notes.append(f"votes: network {net_class}, EMD rate {a.per_rev:.2f}/rev ({emd_class}), "
                         f"mark-minima fit {fit_class}")
    per_rev = float("nan")
    if vib_class != "none":
        imf = big + 1 if from_imf else _vibration_imf(a.imf_rates, n, vib_class)
        per_rev = a.imf_rates[imf - 1][0] if imf else a.per_rev
        if classify_per_rev(per_rev) != vib_class and classify_per_rev(a.slow_sum_rate) == vib_class:
            per_rev = a.slow_sum_rate
            notes.append(f"vibration taken as the sum of IMF {a.vibration_imf} and slower IMFs "
                         f"(rate {per_rev:.2f}/rev)")
        elif imf and imf != a.vibration_imf:
            notes.append(f"vibration taken from IMF {imf} (rate {per_rev:.2f}/rev)")
    amplitude = 0.0 if vib_class == "none" else fits[PER_REV[vib_class]][0]
    envelope_um = math.nan
    if from_imf and vib_class != "none":
        amplitude = a.imf_rates[big][2]
        if a.radius_mm is not None:
            envelope_um, _ = fit_envelope(a.x_mm, a.height_um, a.marks, PER_REV[vib_class], a.feed_mm_s, a.rpm,
                                          a.radius_mm, amplitude)
        if math.isfinite(envelope_um) and envelope_um > _ENVELOPE_MAX_GAIN * amplitude:
            notes.append(f"lower-envelope fit refused ({envelope_um:.2f} um, more than {_ENVELOPE_MAX_GAIN:g} "
                         "times the IMF's): the profile does not constrain it")
            envelope_um = math.nan
        if math.isfinite(envelope_um):
            notes.append(f"too few cuttermarks left for the minima fit; class from the EMD rate, amplitude "
                         f"from the lower-envelope fit ({envelope_um:.2f} um; IMF half peak-to-peak "
                         f"{amplitude:.2f} um): the passes cut away only bound it from below")
            amplitude = envelope_um
        else:
            notes.append("too few cuttermarks left for the minima fit; class from the EMD rate, "
                         "amplitude from the IMF (section 5.2.1: mean half peak-to-peak), which "
                         "underestimates it when neighbouring knives cut the crests away ("
                         + ("no radius for the lower-envelope fit)" if a.radius_mm is None else
                            "no lower-envelope fit: at the Nyquist rate the hidden passes' phase is not seen)"))
    surface_um = fits[1.0][0]
    if vib_class == "once_per_rev":
        surface_um = amplitude
    offsets = None
    if vib_class == "once_per_two_revs":  # not an integer rate: run-out separable (marks.py)
        offsets = fit_vibration(a.marks, 0.5, a.feed_mm_s, a.rpm, knife_offsets=True)[2]
    runouts = runouts_from_minima_um(a.marks, offsets)
    widths = None
    if a.radius_mm is not None:
        widths = runouts_from_widths_um(a.marks, a.radius_mm, a.feed_mm_s, a.rpm)
    notes.extend(_limitations(a, vib_class, runouts_known))
    pca = [] if a.pca3 is None else a.pca3.tolist()
    raw = float(round(min(confidence, 1.0), 3))
    rate = PER_REV.get(vib_class, 1.0)
    if from_imf and vib_class != "none":
        limit = max(DETECTION_THRESHOLD_UM, _EMD_NOISE_FACTOR * a.noise_um, gauge.get(rate, 0.0))
    else:
        limit = _limit(fits, a.marks, rate, gauge)
    return Diagnosis(vib_class, float(per_rev), float(amplitude), pca, runouts, widths,
                     raw, net_class, tuple(notes), a, raw_confidence=raw, surface_amplitude_um=float(surface_um),
                     detection_limit_um=float(limit))


def _limitations(a: Analysis, vib_class: str, runouts_known: bool = False) -> list[str]:
    n = a.knives
    notes = []
    if n == 2:
        notes.append("2 knives: twice-per-revolution vibration is aliased to a constant and cannot "
                     "be seen; once per revolution is at the Nyquist rate (visible amplitude "
                     "A|cos(phase)|)")
    if n == 3:
        notes.append("3 knives: twice per revolution leaves the same marks as once per revolution "
                     "(aliasing); the two cannot be separated")
    if n == 4:
        notes.append("4 knives: twice per revolution is at the Nyquist rate (visible amplitude "
                     "A|cos(phase)|, zero for some imbalance positions)")
    if n >= 10:
        notes.append(f"{n} knives: PCA coefficients of once per revolution and once per two "
                     "revolutions nearly coincide (Tables 5.8-5.9); the EMD rate separates them")
    if vib_class in ("once_per_rev", "twice_per_rev"):
        if runouts_known:
            notes.append("an integer-per-revolution vibration gives every knife a fixed offset: diagnosed "
                         "after the known run-outs; a knife offset the reference does not know (wear) "
                         "still looks like it; runouts_um (as the marks show them) include it")
        else:
            notes.append("an integer-per-revolution vibration gives every knife a fixed offset: it "
                         "cannot be told from knife run-out; runouts_um include it")
    visible = visible_slots(a.marks)
    if visible < n:
        notes.append(f"only {visible} of {n} knives leave marks (the others' are cut away or left as slivers)")
    if a.revs < 4 and vib_class in ("once_per_two_revs", "none"):
        notes.append(f"profile spans {a.revs:.1f} revolutions; once per two revolutions needs "
                     "about four to be reliable")
    return notes
