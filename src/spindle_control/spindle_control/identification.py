"""Identification on demand (chapter 6, section 7.6): sweep record -> black-box model -> grey-box model.

``identify`` estimates on the first half of the sweep and validates on the second (section
6.5.4): N4SID then prediction-error refinement (eq. 6.6, ``subspace.py``) for each order in
``SweepConfig.orders`` (2, 4, 6), with sensor drift and the spindle-synchronous vibration
projected out.  ``choose_order`` takes the lowest order whose validation fit is within
``order_gain_pct`` (1 %) of the best - the thesis' trade-off (4th order at 94-96 %).  The chosen
model is returned balanced with F = B (process noise of eq. 7.18 as an input disturbance: an
output-error fit has no noise model).  When the driver oversampled its probes during the sweep,
the inter-sample model (``inter_sample.py``, one FIR per instant within the period) is fitted on
the same record and kept only if its fit is within 2 % of the black-box model's; without them
no inter-sample model is made, or with ``SweepConfig.zoh_inter_sample`` the identified model's
own ZOH equivalent stands in (``zoh_equivalent.py``: what the samples cannot show, it cannot either).
The procedure, the sweep's aliasing and the thesis' sweep-duration inconsistency:
docs/controller/identification.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .inter_sample import InterSampleModel, fit_inter_sample_model
from .plant_model import IdentificationError, StateSpaceModel
from .subspace import balanced_realisation, fit_pct, n4sid, nuisance_basis, refine_pem, remove_nuisance
from .sweep import SweepConfig
from .zoh_equivalent import zoh_inter_sample_model

__all__ = ["IdentificationResult", "identify", "choose_order", "GREY_BOX_TOLERANCE_PCT"]

GREY_BOX_TOLERANCE_PCT = 2.0


@dataclass
class IdentificationResult:
    model: StateSpaceModel
    order: int
    fit_pct_by_order: dict
    n4sid_fit_pct_by_order: dict
    samples: int
    notes: list = field(default_factory=list)
    raw_fit_pct_by_order: dict = field(default_factory=dict)
    inter_sample: InterSampleModel | None = None

    def to_dict(self) -> dict:
        return {"order": self.order, "fit_pct": self.model.fit_pct,
                "fit_pct_by_order": {str(k): v for k, v in self.fit_pct_by_order.items()},
                "n4sid_fit_pct_by_order": {str(k): v for k, v in self.n4sid_fit_pct_by_order.items()},
                "raw_fit_pct_by_order": {str(k): v for k, v in self.raw_fit_pct_by_order.items()},
                "samples": self.samples, "dc_gain_um_per_v": self.model.dc_gain_um_per_v(), "notes": self.notes,
                "inter_sample": self.inter_sample.to_dict() if self.inter_sample is not None else None}


def choose_order(fits: dict, gain_pct: float = 1.0) -> int:
    """Lowest order whose validation fit is within ``gain_pct`` of the best (section 6.5.4)."""
    best = max(fits.values())
    for order in sorted(fits):
        if fits[order] >= best - gain_pct:
            return order
    return max(fits, key=fits.get)


def identify(u_v, y_um, config: SweepConfig = SweepConfig(), spindle_hz: float | None = None,
             inter_sample: bool = True, y_sub_um=None) -> IdentificationResult:
    """Estimate on the first half, validate on the second (section 6.5.4), choose the order; the
    chosen order's first-half model is returned (balanced, F = B) with its validation fit.

    ``u_v[k]`` is the voltage applied after the measurement ``y_um[k]`` (controller convention, so
    the model is strictly proper).  ``spindle_hz``: the spindle speed during the sweep (the
    thesis' spindle stood still; the simulated one turns at >= 600 rpm), whose synchronous
    vibration is projected out together with the sensor drift.  ``y_sub_um`` (N, M): the
    vertical displacement at M instants within the period each sample closes (probe
    oversampling), for the inter-sample model; None = not recorded.
    """
    u = np.asarray(u_v, dtype=float).ravel()
    y = np.asarray(y_um, dtype=float).ravel()
    if u.shape != y.shape or u.size < 400:
        raise IdentificationError(f"identify: need equal-length u and y with >= 400 samples, got {u.size}/{y.size}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise IdentificationError("identify: the recorded data contain NaN/inf (sensor dropout during the sweep)")
    if np.std(u) <= 0 or np.std(y) < 1e-6:
        raise IdentificationError("identify: no excitation or no response recorded (is the actuator connected?)")
    ts = config.sample_period_s
    half = u.size // 2
    ue, ye, uv, yv = u[:half], y[:half], u[half:], y[half:]
    ne = nuisance_basis(ue.size, ts, spindle_hz)      # the sin/cos pair spans any phase of the spindle
    nv = nuisance_basis(uv.size, ts, spindle_hz)
    ye_clean = remove_nuisance(ue, ye, ne)
    fits, fits_n4, fits_raw = {}, {}, {}
    models = {}
    for order in config.orders:
        a, b, c, _, _ = n4sid(ue, ye_clean, order)
        fits_n4[order] = fit_pct(a, b, c, uv, yv, nv) if np.max(np.abs(np.linalg.eigvals(a))) < 1 else -math.inf
        a, b, c = refine_pem(ue, ye, a, b, c, ne)
        fits[order] = fit_pct(a, b, c, uv, yv, nv)
        fits_raw[order] = fit_pct(a, b, c, uv, yv)
        models[order] = (a, b, c)
    order = choose_order(fits, config.order_gain_pct)
    a, b, c = models[order]
    a, b, c = balanced_realisation(a, b, c)
    model = StateSpaceModel(a, b, c, b.copy(), ts, fits[order], f"sweep N4SID+PEM order {order}")
    notes = [f"order {o}: validation fit {fits[o]:.2f} % (N4SID alone {fits_n4[o]:.2f} %, without removing "
             f"drift/spindle vibration {fits_raw[o]:.2f} %)" for o in config.orders]
    grey = None
    if inter_sample and y_sub_um is None and not config.zoh_inter_sample:
        notes.append("no inter-sample model: the probes were read once per period, and samples at the control "
                     "rate do not show what happens between them (the targets are met at the samples)")
    elif inter_sample and y_sub_um is None:
        try:
            grey = zoh_inter_sample_model(model)
            notes.append(f"inter-sample model: the identified model's ZOH equivalent ({grey.taps.shape[1]} taps; the "
                         "probes were read once per period, so modes above the Nyquist frequency and a dead time "
                         "within the period are not seen)")
        except IdentificationError as err:
            notes.append(f"no inter-sample model: the probes were read once per period and the model has no ZOH "
                         f"equivalent ({err}); the targets are met at the samples")
    elif inter_sample:
        try:
            grey = fit_inter_sample_model(u, y_sub_um, ts, spindle_hz)
        except IdentificationError as err:
            notes.append(f"inter-sample model not available: {err}")
        if grey is not None:
            notes.append(f"inter-sample model: {grey.phases} instants per period, {grey.taps.shape[1]} taps, dead "
                         f"time {1e3 * grey.delay_s(0.05):.2f} ms (5 % of the step), lag {1e3 * grey.delay_s(0.5):.2f} "
                         f"ms (50 %), validation fit {grey.fit_pct:.2f} % (worst instant "
                         f"{min(grey.fit_pct_by_phase):.2f} %)")
            if not grey.fit_pct >= fits[order] - GREY_BOX_TOLERANCE_PCT:
                notes.append(f"inter-sample model rejected: its fit is more than {GREY_BOX_TOLERANCE_PCT} % below the "
                             "black-box model's")
                grey = None
    return IdentificationResult(model, order, {k: round(v, 3) for k, v in fits.items()},
                                {k: round(v, 3) for k, v in fits_n4.items()}, int(u.size), notes,
                                {k: round(v, 3) for k, v in fits_raw.items()}, grey)

