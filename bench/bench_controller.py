#!/usr/bin/env python3
"""Benchmark of the spindle controller core: cost of one ``SpindleController.update`` call.

Cases (rig preset, model identified from the simulated sweep, Table 8.1 reference set):
* ``full_1000rpm``: this controller at 1000 rpm (28 learning harmonics, the most work per sample),
* ``full_5000rpm``: the same at 5000 rpm (5 harmonics),
* ``thesis_lqg``: the thesis' structure (LQG tracking with integral action only, eq. 7.22),
and two baselines measured in the same run: one ``SimulatedSpindle.step`` of the 1 kHz rig plant
and one bare ``LqgCompensator.step`` (the precomputed eq. 7.22 matrices).  The controller is fed
the plant's own samples in lock-step (so revolution boundaries and reference re-targeting are
included); only the ``update`` call is timed, with ``time.perf_counter_ns``.  One core, no
timing assertions anywhere; results are p50/p99/max in microseconds and ratios to the plant step.

Usage: python bench/bench_controller.py [--out FILE] [--samples N]
"""
from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/plant_sim", "src/spindle_control"):
    sys.path.insert(0, str(ROOT / sub))

from plant_sim.machine import SimulatedSpindle, SpindleConfig  # noqa: E402
from spindle_control.controller import Sample, SpindleController  # noqa: E402
from spindle_control.lqg import LqgCompensator  # noqa: E402
from spindle_control.reference import table_8_1_reference  # noqa: E402
from planer_bringup.scenarios import identify_on_machine, preset_controller_config  # noqa: E402

from benchlib import emit  # noqa: E402


def _stats(ns) -> dict:
    us = np.asarray(ns, dtype=float) / 1e3
    return {"p50_us": round(float(np.percentile(us, 50)), 2), "p99_us": round(float(np.percentile(us, 99)), 2),
            "max_us": round(float(us.max()), 1), "mean_us": round(float(us.mean()), 2), "samples": int(us.size)}


def _controller_case(ident, cfg, rpm: float, samples: int, reference=True) -> dict:
    ctl = SpindleController(cfg, ident.model, ident.inter_sample)
    m = SimulatedSpindle(SpindleConfig(rpm=rpm), seed=1)
    r = m.last_reading
    ref = table_8_1_reference(rpm) if rpm in (2000.0, 3000.0, 4000.0, 5000.0) else table_8_1_reference(rpm)
    warm = 500
    ns = np.empty(samples, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(warm + samples):
        if k == 5 and reference:
            ctl.set_reference(ref)
        t0 = clock()
        cmd = ctl.update(Sample(r.sample_index, r.encoder_count, r.index_seen, r.eddy_a_um, r.eddy_b_um, r.rpm,
                                r.time_s))
        t1 = clock()
        vb, vd = cmd.voltage_b_v, cmd.voltage_d_v
        if k >= warm:
            ns[k - warm] = t1 - t0
        r = m.step(vb, vd)
    st = ctl.status()
    out = _stats(ns)
    out.update({"rpm": rpm, "harmonics": st.harmonics, "mode": str(st.mode), "learning": cfg.learning})
    return out


def _plant_case(samples: int) -> dict:
    m = SimulatedSpindle(SpindleConfig(rpm=3000.0), seed=1)
    ns = np.empty(samples, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(samples):
        t0 = clock()
        m.step(1.0, -1.0)
        ns[k] = clock() - t0
    return _stats(ns)


def _lqg_case(ident, samples: int) -> dict:
    from spindle_control.lqg import design_lqg
    cfg = preset_controller_config("rig", thesis=True)
    comp = LqgCompensator(design_lqg(ident.model, cfg.alpha, cfg.beta, cfg.rho, cfg.gamma))
    rng = np.random.default_rng(0)
    ys = rng.normal(0, 0.1, samples).tolist()
    ns = np.empty(samples, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(samples):
        y = ys[k]
        t0 = clock()
        comp.step(y, 1.0)
        ns[k] = clock() - t0
    return _stats(ns)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--samples", type=int, default=20000, help="timed samples per case")
    args = ap.parse_args(argv)
    if args.samples < 100:
        print("bench_controller: --samples must be >= 100", file=sys.stderr)
        return 2
    t_ident = time.perf_counter()
    ident = identify_on_machine("rig", seed=0)
    t_ident = time.perf_counter() - t_ident
    gc_was = gc.isenabled()
    gc.disable()
    try:
        plant = _plant_case(args.samples)
        lqg = _lqg_case(ident, args.samples)
        full_1000 = _controller_case(ident, preset_controller_config("rig"), 1000.0, args.samples)
        full_5000 = _controller_case(ident, preset_controller_config("rig"), 5000.0, args.samples)
        thesis = _controller_case(ident, preset_controller_config("rig", thesis=True), 3000.0, args.samples)
    finally:
        if gc_was:
            gc.enable()
    doc = {
        "benchmark": "spindle_control.SpindleController.update",
        "unit": "microseconds per control period (1 kHz: budget 1000 us; target well under 100 us)",
        "cases": {"full_1000rpm": full_1000, "full_5000rpm": full_5000, "thesis_lqg_3000rpm": thesis},
        "baselines": {"plant_step_1khz_rig": plant, "lqg_compensator_step": lqg},
        "ratios_to_plant_step_p50": {k: round(v["p50_us"] / plant["p50_us"], 2)
                                     for k, v in (("full_1000rpm", full_1000), ("full_5000rpm", full_5000),
                                                  ("thesis_lqg_3000rpm", thesis))},
        "identification_s": round(t_ident, 2),
        "model_order": ident.order,
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "platform": platform.platform(),
                    "cpu_count": os.cpu_count()},
    }
    emit(doc, args.out, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
