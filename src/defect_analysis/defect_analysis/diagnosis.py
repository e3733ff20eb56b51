"""Vibration-defect diagnosis of one measured profile: filter -> EMD -> PCA -> network.

Pipeline (thesis chapter 5):

1. Validate (``DiagnosisInputError``), resample uniformly, remove roughness with the 0.1 mm
   Gaussian filter (section 5.5, eq. 5.12-5.13).  Steps 1-3: ``profile_analysis``.
2. EMD (section 5.2): the vibration is the first IMF whose rate (eq. 5.5-5.8) is clearly below the
   mark rate (IMF 2, or IMF 1 when the vibration wiped out the marks); ``per_rev`` is that rate.
3. PCA of the envelopes (section 5.4) -> nine coefficients -> the competitive network for this knife
   count (section 5.4.3) votes for a class.
4. Beyond the thesis: a sinusoid of each candidate rate fitted to the marks' lowest points
   (``marks.py``) gives the amplitude (section 5.6: PCA gives none) and decides where the network
   and the EMD rate disagree (lower confidence, a note); below the detection threshold it is "none".
   Where the marks are cut away (section 5.3) the lower-envelope fit (``envelope_fit.py``) gives it.
   Step 4: ``decision``.
5. Conditioning (``conditioning.py``): with the knives' known effective run-outs, each mark is raised
   by its knife's and steps 1-4 run on what is left.  The detection limit of each rate is then what the
   run-outs' stated error can leave on the fit (worst case) plus 4 standard errors of the fit (the
   camera's height noise); below it, "none".  The probes' once-per-rev amplitude, when given, is compared
   with the surface's (a gross disagreement is a note); where they contradict the diagnosis the raw
   score drops one agreement tier (the probes are a further witness).  Steps 5-6: here (``diagnose``).
6. Confidence: the vote agreement (raw) mapped by the isotonic calibration fitted on held-out
   records (``calibration.py``, ``models/confidence_v1.json``).

A profile samples the cutterhead once per knife pass, so some vibrations are aliased or look like
run-out (``profile_analysis.observable_vibration``). The limits, and the pipeline step by step:
``docs/diagnosis.md``.
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import calibration as calib
from . import conditioning as cond
from .competitive import NetworkBank
from .decision import RAW_TIERS, Diagnosis, decide, rate_detection_limit_um
from .envelope_fit import fit_envelope
from .gaussian_filter import DEFAULT_CUTOFF_MM
from .marks import runouts_from_minima_um, visible_slots
from .profile_analysis import PER_REV, VIBRATION_CLASSES, Analysis, DiagnosisInputError, analyse_profile

__all__ = ["DEFAULT_MODEL_PATH", "diagnose", "load_model"]

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "competitive_v1.json"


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
        rate_detection_limit_um(final.fits_um, final.marks, 1.0, gauge)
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
    limit = rate_detection_limit_um(final.fits_um, final.marks, PER_REV[best], gauge)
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
