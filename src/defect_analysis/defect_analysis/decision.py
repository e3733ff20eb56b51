"""Step 4 of the diagnosis (thesis chapter 5 and beyond): the class, its amplitude and the raw confidence.

``decide`` takes three votes on an ``Analysis`` (``profile_analysis``): the competitive network on the
PCA coefficients (section 5.4.3), the EMD rate (eq. 5.8) classified on a log scale, and the sinusoid of
each class's rate fitted to the marks' lowest points (``marks.fit_vibration``; section 5.6: PCA gives
no amplitude), the fit breaking ties.  A class is detected only when its fitted amplitude reaches its
detection limit (``detection_limit_um``: ``DETECTION_THRESHOLD_UM``, or what the removed run-outs'
errors can leave plus 4 standard errors of the fit); none detected is "none".  Where a vibration far
larger than the marks cut most of them away (section 5.3) the EMD decides and the amplitude comes from
the IMF or the lower-envelope fit (``envelope_fit``).  The raw confidence is the vote agreement
(``RAW_TIERS``: one, "none" above half the threshold, two, three votes), mapped afterwards by the
isotonic calibration (``calibration``).  ``Diagnosis`` is the result, with notes on what a profile
cut by N knives cannot show (aliasing, run-out).  Pure numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .competitive import NetworkBank
from .envelope_fit import fit_envelope
from .marks import CutterMarks, fit_vibration, runouts_from_minima_um, runouts_from_widths_um, visible_slots
from .pca import features
from .profile_analysis import PER_REV, WAVINESS_RATE_FRACTION, Analysis, classify_per_rev, vibration_imf

__all__ = ["DETECTION_THRESHOLD_UM", "RAW_TIERS", "Diagnosis", "decide", "detection_limit_um",
           "rate_detection_limit_um", "within_knife_rms_um"]

DETECTION_THRESHOLD_UM = 0.5  # smallest vibration amplitude reported as a defect
RAW_TIERS = (0.45, 0.6, 0.7, 0.9)  # raw scores of decide(): one, "none" above half the threshold, two, three votes
_EMD_NOISE_FACTOR = 6.0  # an IMF this many roughness sigmas high is not roughness
_ENVELOPE_MAX_GAIN = 6.0  # a lower-envelope amplitude beyond 6x the IMF's half peak-to-peak is not believed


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


def rate_detection_limit_um(fits, marks: CutterMarks, rate: float, gauge: dict) -> float:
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
    detected = [c for c in visible
                if _significant(visible[c], len(a.marks), rate_detection_limit_um(fits, a.marks, PER_REV[c], gauge))]
    # A vibration much larger than the marks cuts most of them away (section 5.3): too few
    # lowest points remain for the fit, but the EMD still sees it (IMF 1 or 2 slower than the
    # marks).  Then the EMD amplitude stands in.
    # The vibration then dominates the profile: take the largest of the slow IMFs.
    slow = [i for i, (rate, n_p, _) in enumerate(a.imf_rates)
            if math.isfinite(rate) and rate < WAVINESS_RATE_FRACTION * n and n_p >= 0.5]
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
        limit = rate_detection_limit_um(fits, a.marks, 1.0, gauge)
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
        imf = big + 1 if from_imf else vibration_imf(a.imf_rates, n, vib_class)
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
        limit = rate_detection_limit_um(fits, a.marks, rate, gauge)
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
