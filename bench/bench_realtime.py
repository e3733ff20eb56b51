"""Quality in real time across processes against the lock-step reference (``planer_bringup.realtime``).

tracking and imbalance at 3000 rpm, spindle_plant (mode realtime) and lqg_controller each in its own
process, for the command horizon {default (ControllerConfig, 300), 0} x {0, 2} CPU-bound load processes, and
under load 2 also with the plant and the controller at SCHED_RR priority 20 (``chrt -r 20``, as a machine runs
its real-time loop; skipped where this user may not); beside them the
lock-step figure of the same scenario, preset and seed (in-process, ``scenarios.run_tracking`` /
``run_imbalance``). Choices:
* Plant seeds 0-4 (``--seeds``): the figure depends on the noise and power-up angle by more than real
  time changes it, so one seed says little; medians are reported and the ratio is taken seed by seed.
* 100 revolutions measured (the scenarios' 20 leave the figure noisier), after 3 s of settling in both
  loops: the real-time start is not the lock-step one (the controller may have tracked the reference
  for a while or not at all when the window opens, and early periods run under start-up load), and
  1.5 s left some real-time runs in the learning's transient (2 % falling to 0.15 % over 1.4 s).
* The lock-step reference is the plant as spindle_plant runs it: integrated at 10 kHz, each sample
  carrying the probe readings within its period (the node's default ``probe_oversampling``), so the
  controller uses its inter-sample model in both.
* The model is identified once (lock-step) and loaded by lqg_controller from a knowledge base; one more
  tracking run under load 2 identifies in real time through Identify, its fit beside the lock-step fit.
Ratios: real-time / lock-step average error (reduction for imbalance), predicted fraction of the periods,
horizon 0 / default.
"""
import argparse
import math
import os
import statistics
import sys
import tempfile

from planer_bringup import realtime, scenarios
from planer_bringup.graph_runner import GraphError, rt_prefix
from spindle_control.controller_config import ControllerConfig

from benchlib import emit

RPM = 3000.0
PRESET = "rig"
HORIZONS = (ControllerConfig.horizon_samples, 0)
LOADS = (0, 2)
RT_PRIORITY = 20        # beside the default policy: the plant and the controller under SCHED_RR (chrt -r 20)
FIGURE = {"tracking": "average_error_pct", "imbalance": "reduction_pct"}
MEASURE_REVS = 100      # 2 s at 3000 rpm: five times the scenarios' 20, the figure's noise shrinks with it
SETTLE_S = 3.0          # both loops: the scenarios' 1.5 s leave some real-time runs in the learning's transient
DEADLINE_KEYS = ("samples", "fresh", "predicted", "held", "zero", "watchdog_trips", "driver_watchdog_trips",
                 "controller_watchdog_trips", "rearms", "late", "skipped", "latency_p50_us", "latency_p99_us",
                 "predicted_fraction", "zero_fraction")


def _ratio(a, b):
    """a / b, None when either is missing or not finite or b is 0."""
    ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in (a, b))
    return a / b if ok and b else None


def _brief(out: dict, scenario: str) -> dict:
    keep = {FIGURE[scenario]: out[FIGURE[scenario]], "deadline": {k: out["deadline"].get(k) for k in DEADLINE_KEYS},
            "horizon_samples": out["horizon_samples"], "load_processes": out["load_processes"],
            "identification": out["identification"], "wall_s": round(out["wall_s"], 1)}
    if scenario == "tracking":
        keep["efficiency_pct"] = out["efficiency_pct"]
    else:
        keep["uncontrolled_amplitude_um"] = out["uncontrolled_amplitude_um"]
        keep["controlled_amplitude_um"] = out["controlled_amplitude_um"]
    if "deadline_settle_and_measure" in out:
        keep["deadline_settle_and_measure"] = out["deadline_settle_and_measure"]
    return keep


def _median(values):
    vals = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return float(statistics.median(vals)) if vals else None


def _controlled_phase(runs: list) -> dict:
    """The settle + measure counters summed over the seeds' runs (start-up and shutdown excluded)."""
    keys = ("samples_published", "fresh", "predicted", "held", "zero", "late", "skipped", "driver_watchdog_trips",
            "controller_watchdog_trips", "controller_rearms")
    total = {k: sum(int(r.get("deadline_settle_and_measure", {}).get(k) or 0) for r in runs) for k in keys}
    n = total["samples_published"]
    total["predicted_fraction"] = total["predicted"] / n if n else None
    total["zero_fraction"] = total["zero"] / n if n else None
    return total


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seeds", default="0,1,2,3,4", help="plant seeds (noise and power-up angle), comma-separated")
    p.add_argument("--scenarios", default="tracking,imbalance")
    p.add_argument("--out")
    args = p.parse_args(argv)
    seeds = [int(v) for v in args.seeds.split(",")]
    try:
        rr = bool(rt_prefix(RT_PRIORITY))
    except GraphError as err:             # this user may not use SCHED_RR: the default policy only
        print(f"bench_realtime: no SCHED_RR runs: {err}", file=sys.stderr, flush=True)
        rr = False
    print("bench_realtime: lock-step identification", file=sys.stderr, flush=True)
    ident = scenarios.identify_on_machine(PRESET, seeds[0])
    lockstep_fit = float(ident.fit_pct_by_order[ident.order])
    result = {"rpm": RPM, "preset": PRESET, "seeds": seeds,
              "lockstep_identification": {"fit_pct": lockstep_fit, "order": int(ident.order)}, "scenarios": {}}
    with tempfile.TemporaryDirectory(prefix="planer-bench-rt-") as tmp:
        kb_path = realtime.save_gains(ident, os.path.join(tmp, "kb.yaml"), RPM)
        for scenario in args.scenarios.split(","):
            if scenario == "tracking":
                def run_lock(*a):
                    return scenarios.run_tracking(*a, measure_revs=MEASURE_REVS, settle_s=SETTLE_S)
            else:
                def run_lock(*a):
                    return scenarios.run_imbalance(*a, measure_revs=MEASURE_REVS, settle_s=SETTLE_S)
            figure = FIGURE[scenario]
            lock = {}
            for seed in seeds:
                print(f"bench_realtime: {scenario} lock-step, seed {seed}", file=sys.stderr, flush=True)
                lock[seed] = run_lock(RPM, PRESET, seed, ident)[figure]
            s = {"figure": figure, "lockstep": {figure: _median(lock.values()), "by_seed": lock}, "realtime": {}}
            runs_to_do = [(h, load, 0) for h in HORIZONS for load in LOADS]
            if rr:
                runs_to_do += [(h, LOADS[-1], RT_PRIORITY) for h in HORIZONS]
            for horizon, load, prio in runs_to_do:
                name = f"horizon_{horizon}_load_{load}" + (f"_rr_{prio}" if prio else "")
                by_seed = {}
                for seed in seeds:
                    print(f"bench_realtime: {scenario} real time, {name}, seed {seed}", file=sys.stderr,
                          flush=True)
                    out = realtime.run_realtime(scenario, RPM, seed, horizon, load, preset=PRESET,
                                                kb_path=kb_path, measure_revs=MEASURE_REVS, rt_priority=prio,
                                                settle_s=SETTLE_S)
                    by_seed[seed] = r = _brief(out, scenario)
                    r["realtime_over_lockstep"] = _ratio(r[figure], lock[seed])
                runs = list(by_seed.values())
                s["realtime"][name] = {
                    figure: _median(r[figure] for r in runs), "horizon_samples": horizon, "load_processes": load,
                    "rt_priority": prio,
                    "realtime_over_lockstep": _median(r["realtime_over_lockstep"] for r in runs),
                    "deadline": _controlled_phase(runs), "by_seed": by_seed}
            for load in LOADS:
                h0, h = s["realtime"][f"horizon_0_load_{load}"], s["realtime"][f"horizon_{HORIZONS[0]}_load_{load}"]
                s[f"horizon_0_over_default_load_{load}"] = {
                    figure: _ratio(h0[figure], h[figure]),
                    "zero_periods": (h0["deadline"]["zero"], h["deadline"]["zero"]),
                    "watchdog_trips": (h0["deadline"]["driver_watchdog_trips"] + h0["deadline"][
                        "controller_watchdog_trips"], h["deadline"]["driver_watchdog_trips"] + h["deadline"][
                        "controller_watchdog_trips"])}
            result["scenarios"][scenario] = s
        print("bench_realtime: tracking, real-time Identify under load 2", file=sys.stderr, flush=True)
        out = realtime.run_realtime("tracking", RPM, seeds[0], HORIZONS[0], 2, preset=PRESET, kb_path=None,
                                    measure_revs=MEASURE_REVS, settle_s=SETTLE_S)
        brief = _brief(out, "tracking")
        result["realtime_identify_load_2"] = dict(brief, deadline=_controlled_phase([brief]),
                                                  lockstep_fit_pct=lockstep_fit,
                                                  realtime_fit_pct=out["identification"]["fit_pct"])
    emit(result, args.out, indent=2)


if __name__ == "__main__":
    main()
