"""Figures over the plant family (``plant_sim.family``): the controller on machines it was not built for.

For each plant seed the plant is identified once (section 6.5 sweep, with the probes read at 10 kHz
for the inter-sample model) and the scenario runs at each speed, in-process and lock-step as
``scenarios`` does.  Every run is made twice: with this controller (LQG + harmonic learning, the
project's addition to the thesis) and with the thesis' structure (the LQG of chapter 7 tuned as
``preset_controller_config(thesis=True)``, no learning, no feedforward; for ``imbalance`` also with
the thesis' feedforward, eq. 7.23-7.25).  The summary gives per speed and over all runs the worst
and the median, with the plant of the worst, and whether the bar of each scenario is met.
Plants run in parallel worker processes (``jobs``); results do not depend on ``jobs``.
"""
from __future__ import annotations

import math
import multiprocessing
import re
import statistics
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

__all__ = ["FAMILY_SPEEDS", "BARS", "parse_plant_seeds", "run_plant", "run_family", "summarise"]

FAMILY_SPEEDS = (2000.0, 3000.0, 4000.0, 5000.0)
# scenario -> (figure, thesis-structure figure keys, better, bar): the acceptance bar over the family
BARS = {
    "tracking": {"figure": "average_error_pct", "better": "lower", "bar": 1.5, "goal": 1.0},
    "imbalance": {"figure": "reduction_pct", "better": "higher", "bar": 95.0},
    "tracking-imbalance": {"figure": "efficiency_pct", "better": "higher", "bar": 97.0},
}
MAX_PLANT_SEEDS = 1000
PROBE_OVERSAMPLING = (1, 10)     # probe readings per period: once (no sub-period readings) or at 10 kHz


class FamilyError(ValueError):
    """Bad family arguments (which, what, expected)."""


def parse_plant_seeds(text: str) -> list:
    """'1-20', '3', '1,4,7-9' -> sorted unique ints >= 0 (at most MAX_PLANT_SEEDS)."""
    seeds = set()
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise FamilyError(f"--plant-seeds {text!r}: expected seeds >= 0 as 'N', 'A-B' or a comma list "
                              f"(e.g. 1-20), got {part!r}")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if hi < lo:
            raise FamilyError(f"--plant-seeds {text!r}: range {part!r} runs backwards (expected A <= B)")
        seeds.update(range(lo, hi + 1))
        if len(seeds) > MAX_PLANT_SEEDS:
            raise FamilyError(f"--plant-seeds {text!r}: more than {MAX_PLANT_SEEDS} plants")
    return sorted(seeds)


def _pulses(out: dict) -> list:
    return [{"knife": p["knife"], "reference_um": p["reference_um"], "error_pct": p["error_pct"]}
            for p in out["pulses"]]


def run_plant(scenario: str, plant_seed: int, speeds=FAMILY_SPEEDS, seed: int = 0, hold: str = "zoh",
              probe_oversampling: int = 10, zoh_inter_sample: bool = False,
              blind_nyquist_fraction: float | None = None) -> dict:
    """One family plant: identification, then ``scenario`` at each speed with both controllers;
    ``hold``: the driver's set-point hold (``plant_sim.machine.HOLDS``); ``probe_oversampling``: probe
    readings per period the driver gives (10: at 10 kHz; 1: once per period, no sub-period readings);
    ``zoh_inter_sample``: without them, the identified model's ZOH equivalent between the samples;
    ``blind_nyquist_fraction``: the controller's learned band without an inter-sample model (None: its
    default, the full band)."""
    from plant_sim.family import draw_family_plant
    from . import scenarios as sc
    if probe_oversampling not in PROBE_OVERSAMPLING:
        raise FamilyError(f"probe_oversampling = {probe_oversampling}: expected one of {PROBE_OVERSAMPLING}")
    kw = {"plant_seed": plant_seed, "hold": hold, "oversample": probe_oversampling}
    res = sc.identify_on_machine("family", seed, zoh_inter_sample=zoh_inter_sample, **kw)
    thesis_cfg = replace(sc.preset_controller_config("family", thesis=True), learning=False, feedforward=False)
    cfg = sc.preset_controller_config("family", **({} if blind_nyquist_fraction is None else
                                                   {"blind_nyquist_fraction": blind_nyquist_fraction}))
    runs = []
    for rpm in speeds:
        if scenario == "imbalance":
            o = sc.run_imbalance(rpm, "family", seed, res, cfg, **kw)
            runs.append({"rpm": rpm, "reduction_pct": o["reduction_pct"],
                         "uncontrolled_amplitude_um": o["uncontrolled_amplitude_um"],
                         "controlled_amplitude_um": o["controlled_amplitude_um"],
                         "saturation_count": o["controlled_saturation_count"],
                         "thesis_structure": {"reduction_pct": o["feedback_only_reduction_pct"],
                                              "amplitude_um": o["feedback_only_amplitude_um"]},
                         "thesis_feedforward": {"reduction_pct": o["hybrid_feedforward_reduction_pct"],
                                                "amplitude_um": o["hybrid_feedforward_amplitude_um"]}})
            continue
        run = sc.run_tracking if scenario == "tracking" else sc.run_tracking_imbalance
        o = run(rpm, "family", seed, res, cfg, **kw)
        t = run(rpm, "family", seed, res, thesis_cfg, **kw)
        runs.append({"rpm": rpm, "average_error_pct": o["average_error_pct"], "efficiency_pct": o["efficiency_pct"],
                     "pulses": _pulses(o), "saturation_count": o["saturation_count"],
                     "peak_voltage_v": o["peak_voltage_v"], "harmonics": o["harmonics"],
                     "thesis_structure": {"average_error_pct": t["average_error_pct"],
                                          "efficiency_pct": t["efficiency_pct"], "pulses": _pulses(t)}})
    g = res.inter_sample
    ident = {"order": res.order, "fit_pct": res.model.fit_pct, "dc_gain_um_per_v": res.model.dc_gain_um_per_v(),
             "inter_sample": None if g is None else {
                 "source": g.source, "fit_pct": g.fit_pct, "taps": int(g.taps.shape[1]), "dead_time_s": g.delay_s(0.05),
                 "lag_s": g.delay_s(0.5)}}
    return {"plant_seed": plant_seed, "plant": draw_family_plant(plant_seed).to_dict(), "hold": hold,
            "probe_oversampling": probe_oversampling, "identification": ident, "runs": runs}


def _figure(run: dict, scenario: str, thesis: bool) -> float:
    key = BARS[scenario]["figure"]
    return (run["thesis_structure"] if thesis else run)[key]


def summarise(scenario: str, plants: list) -> dict:
    """Worst and median per speed and overall, for this controller and the thesis structure."""
    bar = BARS[scenario]
    lower = bar["better"] == "lower"

    def stats(rows):          # rows: (value, plant_seed, rpm)
        rows = [r for r in rows if r[0] is not None and math.isfinite(r[0])]
        if not rows:
            return {}
        worst = max(rows) if lower else min(rows)
        return {"worst": worst[0], "worst_plant_seed": worst[1], "worst_rpm": worst[2],
                "median": statistics.median(r[0] for r in rows), "runs": len(rows)}

    out = {"figure": bar["figure"], "better": bar["better"], "bar": bar["bar"]}
    if "goal" in bar:
        out["goal"] = bar["goal"]
    for name, thesis in (("controller", False), ("thesis_structure", True)):
        rows = [(_figure(r, scenario, thesis), p["plant_seed"], r["rpm"]) for p in plants for r in p["runs"]]
        per = {}
        for rpm in sorted({r[2] for r in rows}):
            per[f"{rpm:g}"] = stats([r for r in rows if r[2] == rpm])
        s = stats(rows)
        s["per_rpm"] = per
        if s.get("runs"):
            s["meets_bar"] = bool(s["worst"] <= bar["bar"]) if lower else bool(s["worst"] >= bar["bar"])
        out[name] = s
    return out


def run_family(scenario: str, plant_seeds: list, speeds=FAMILY_SPEEDS, seed: int = 0, jobs: int = 1,
               progress: bool = True, hold: str = "zoh", probe_oversampling: int = 10,
               zoh_inter_sample: bool = False, blind_nyquist_fraction: float | None = None) -> dict:
    """``scenario`` over ``plant_seeds`` (one worker process per plant, ``jobs`` at a time)."""
    if scenario not in BARS:
        raise FamilyError(f"scenario {scenario!r}: the family runs {tuple(BARS)}")
    from planer_tools.progress import phase
    results = {}
    with phase(f"{scenario} over {len(plant_seeds)} family plants", len(plant_seeds), progress, "plants") as bar:
        if jobs <= 1:
            for ps in plant_seeds:
                results[ps] = run_plant(scenario, ps, speeds, seed, hold, probe_oversampling, zoh_inter_sample,
                                        blind_nyquist_fraction)
                bar.update(1)
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futures = {pool.submit(run_plant, scenario, ps, tuple(speeds), seed, hold, probe_oversampling,
                                       zoh_inter_sample, blind_nyquist_fraction): ps
                           for ps in plant_seeds}
                from concurrent.futures import as_completed
                for f in as_completed(futures):
                    results[futures[f]] = f.result()
                    bar.update(1)
    plants = [results[ps] for ps in plant_seeds]
    return {"scenario": scenario, "preset": "family", "seed": seed, "hold": hold,
            "probe_oversampling": probe_oversampling, "zoh_inter_sample": zoh_inter_sample,
            "blind_nyquist_fraction": blind_nyquist_fraction,
            "speeds_rpm": list(speeds),
            "plant_seeds": list(plant_seeds), "plants": plants, "summary": summarise(scenario, plants),
            "note": "controller = LQG + harmonic learning (the project's addition to the thesis); thesis_structure "
                    "= the thesis' LQG alone (no learning, no feedforward)"}
