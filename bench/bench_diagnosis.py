#!/usr/bin/env python3
"""Benchmark of defect_analysis.diagnose: diagnoses per second on a 20-cuttermark profile.

Case: Table 5.1 (4 knives, 75 mm, 3000 rpm, 600 mm/s), 3 um once per revolution, 5 revolutions
(20 cuttermarks), 0.01 mm samples with 0.3 um roughness.  Baselines in the same run: the EMD
step alone and simulate_surface for the same case; plus the time to generate the training set
and train (``--records``, default the packaged 720).  One core, no timing assertions anywhere.

Usage: python bench/bench_diagnosis.py [--out FILE] [--quick] [--records N]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "src" / "plant_sim"), str(ROOT / "src" / "defect_analysis")]

from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface  # noqa: E402

from defect_analysis import diagnosis, emd, training  # noqa: E402

from benchlib import rate  # noqa: E402

PARAMS = CuttingParams((75.0,) * 4, 600.0, 3000.0, 3.0, 1.0, -math.pi / 2)




def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON result to this file")
    ap.add_argument("--quick", action="store_true", help="short timings and a 72-record training run")
    ap.add_argument("--records", type=int, default=None, help="training records (default 720, quick 72)")
    args = ap.parse_args(argv)
    min_time = 0.1 if args.quick else 1.0
    records = args.records or (72 if args.quick else training.DEFAULT_RECORDS)

    surface = simulate_surface(PARAMS, revs=5, check=False)
    x, z = resample_uniform(surface, 0.01, exact=False)
    z = z + np.random.default_rng(0).normal(0, 0.3, z.size)
    model = diagnosis.load_model()
    d = diagnosis.diagnose(x, z, 4, 3000, 600, 75, model=model)
    a = d.analysis

    diag_rate = rate(lambda: diagnosis.diagnose(x, z, 4, 3000, 600, 75, model=model), min_time)
    emd_rate = rate(lambda: emd.decompose(a.height_um, (a.prominence_um, 0.05)), min_time)
    sim_rate = rate(lambda: simulate_surface(PARAMS, revs=5, check=False), min_time)
    t0 = time.perf_counter()
    _, stats = training.train(1, records)
    train_total = time.perf_counter() - t0

    result = {
        "case": "Table 5.1, 3 um once/rev, 5 revs = 20 cuttermarks, 0.01 mm samples, 0.3 um noise",
        "marks": len(surface.marks), "samples": int(x.size), "diagnosed": d.vibration_class,
        "diagnoses_per_s": round(diag_rate, 2),
        "emd_alone_per_s": round(emd_rate, 2),
        "simulate_surface_per_s": round(sim_rate, 1),
        "ratio_diagnose_to_emd": round(diag_rate / emd_rate, 3),
        "ratio_diagnose_to_simulate": round(diag_rate / sim_rate, 4),
        "training_records": records, "training_used": stats["used"],
        "training_generate_s": stats["generate_s"], "training_train_s": stats["train_s"],
        "training_total_s": round(train_total, 2),
        "python": platform.python_version(), "machine": platform.machine(),
    }
    text = json.dumps(result)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
