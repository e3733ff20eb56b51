"""The real-time scenarios' figures, from the plant's truth log and its counters (plain functions).

``evaluate`` cuts the plant's ground-truth log (``truth_log``: 10 kHz rows, rig) into the scenario's windows
by ``sample_index`` and applies the lock-step scenarios' evaluators (``evaluation.pulse_errors``, eq. 8.2;
``vibration_amplitudes``); ``deadline_block`` is what each period got (fresh, predicted, held, zero) and the
watchdog trips of driver and controller.
"""
from __future__ import annotations

import math

import numpy as np

from .graph_runner import GraphError
from plant_sim.truth_log import load_truth

__all__ = ["PLANT_STATUS_KEYS", "deadline_block", "evaluate", "plant_counters", "truth_window"]

REALTIME_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance", "cutting")
PLANT_STATUS_KEYS = ("samples_published", "fresh", "predicted", "held", "zero", "driver_watchdog_trips", "late",
                     "skipped", "missed", "stale_commands")


def truth_window(rec: dict, first_index: int, periods: int, what: str) -> dict:
    """The rows of control periods ``first_index`` .. ``first_index + periods - 1`` (the evaluators' record)."""
    idx = rec["sample_index"]
    sel = (idx >= first_index) & (idx < first_index + periods)
    have = np.unique(idx[sel]).size
    if have < periods:
        span = f"{idx.min()}..{idx.max()}" if idx.size else "none"
        raise GraphError(f"{what}: the plant's truth log holds {have} of the {periods} periods from sample "
                         f"{first_index} (it holds samples {span})")
    return {k: v[sel] for k, v in rec.items() if k != "sample_index"}


def deadline_block(plant: dict, status: dict) -> dict:
    """The deadline figures of a run: the plant driver's counters and the controller's watchdog/re-arms."""
    driver = int(plant.get("driver_watchdog_trips", 0))
    ctl = int(status.get("watchdog_trips", 0))
    samples = int(plant.get("samples", 0))
    out = {k: int(plant[k]) for k in ("samples", "fresh", "predicted", "held", "zero", "late", "skipped",
                                      "stale_commands") if k in plant}
    out.update({"watchdog_trips": driver + ctl, "driver_watchdog_trips": driver, "controller_watchdog_trips": ctl,
                "rearms": int(status.get("rearms", 0)),
                "latency_p50_us": _num(plant.get("latency_p50_us")),
                "latency_p99_us": _num(plant.get("latency_p99_us")),
                "predicted_fraction": int(plant.get("predicted", 0)) / samples if samples else math.nan,
                "zero_fraction": int(plant.get("zero", 0)) / samples if samples else math.nan})
    return out


def _num(v) -> float:
    return float(v) if v is not None else math.nan


def evaluate(scenario: str, truth_path: str, windows: dict, reference=None) -> dict:
    """The scenario's figures and the deadline counters from the plant's truth log.

    ``windows``: name -> (first sample_index, periods): ``measure`` (tracking, tracking-imbalance) or
    ``uncontrolled`` and ``controlled`` (imbalance); none for cutting (its figures are the ground-truth
    qualities).  ``reference``: the RunoutReference tracked (tracking scenarios).
    """
    from .evaluation import pulse_errors, vibration_amplitudes
    rec, plant = load_truth(truth_path)
    out = {}
    if scenario in ("tracking", "tracking-imbalance"):
        w = truth_window(rec, *windows["measure"], what="measure window")
        out.update(pulse_errors(w, reference))
        out["peak_voltage_v"] = float(np.max(np.abs(w["voltage_v"])))
    elif scenario == "imbalance":
        unc = vibration_amplitudes(truth_window(rec, *windows["uncontrolled"], what="uncontrolled window"))
        ctl_w = truth_window(rec, *windows["controlled"], what="controlled window")
        ctl = vibration_amplitudes(ctl_w)
        out.update({"uncontrolled_amplitude_um": unc["amplitude_um"],
                    "uncontrolled_first_harmonic_um": unc["first_harmonic_um"],
                    "uncontrolled_raw_amplitude_um": unc["raw_amplitude_um"],
                    "controlled_amplitude_um": ctl["amplitude_um"],
                    "controlled_first_harmonic_um": ctl["first_harmonic_um"],
                    "controlled_raw_amplitude_um": ctl["raw_amplitude_um"],
                    "reduction_pct": 100.0 * (1.0 - ctl["amplitude_um"] / unc["amplitude_um"]),
                    "peak_voltage_v": float(np.max(np.abs(ctl_w["voltage_v"])))})
    elif scenario != "cutting":
        raise ValueError(f"scenario {scenario!r}: expected one of {', '.join(REALTIME_SCENARIOS)}")
    out["windows"] = {k: {"first_sample": int(a), "periods": int(n)} for k, (a, n) in windows.items()}
    out["_plant_counters"] = plant
    return out


def plant_counters(plant: dict, keys=PLANT_STATUS_KEYS) -> dict:
    """The plant's /diagnostics KeyValues as integers (the ``keys`` present)."""
    out = {}
    for k in keys:
        try:
            out[k] = int(float(plant[k]))
        except (KeyError, ValueError):
            pass
    return out


def _status(st) -> dict:
    if st is None:
        return {}
    return {"mode": int(st.mode), "watchdog_trips": int(st.watchdog_trips), "rearms": int(st.rearms),
            "reference_revision": int(st.reference_revision), "model_revision": int(st.model_revision),
            "saturation_count": int(st.saturation_count), "samples_processed": int(st.samples_processed),
            "tracking_samples": int(st.tracking_samples), "last_fault_reason": st.last_fault_reason}
