"""Soak (not a unit test): the two-process real-time loop for 10 minutes on a loaded machine.

spindle_plant (mode realtime, 3000 rpm, 735 g mm imbalance) and lqg_controller (gains from identification on
the simulated rig, loaded from a knowledge base; command horizon default 300 samples), each in its own
process as ``ros2 run`` starts them (``planer_bringup.graph_runner``), beside ``--load N`` CPU-bound
processes (default 2). Per window (default 1 minute), as deltas: the plant driver's deadline counters from
its /diagnostics (fresh, predicted, held, zero periods, driver watchdog trips, late, skipped), the
controller's watchdog trips and re-arms and the fraction answered in tracking (ControllerStatus), the
predicted fraction, and the resident memory of the plant and controller processes; growth first to last.
Then a ``--baseline-minutes`` run (default 2) with horizon 0 beside it: the ratio of watchdog trips and
zero periods per minute shows what the horizon saves.

The plant and the controller run under SCHED_RR 20 (``chrt -r 20``) where this user may, as a machine runs its
real-time loop (ros2_control's controller manager asks for SCHED_FIFO 50); the load processes keep the default
policy. ``--rt-priority 0`` runs the loop at the default policy; after the main run and the baseline, a
``--default-policy-minutes`` run (default 2) at the default policy with the main run's horizon stands beside
them. After the loop has closed, the soak's observer stops taking the 1 kHz samples: its figures are the
nodes' own counters, and a third 1 kHz process is not the machine's.

Last, ``--graph-minutes`` (default 10) of the whole machine graph, one process per node as the launch file
starts them (``graph_specs.cutting_graph_nodes`` with the corrector: plant, controller identified through
Identify, reference, camera, pipeline, corrector, classifier): each node's resident memory per window, its
peak, and its growth after the first minute (the bar: at most 5 %; no node above 500 MB).

Run: `make soak` or `tools/with-env python bench/soak.py --minutes 10`.
"""
import argparse
import math
import os
import sys
import tempfile
import time

from bench_controller_node import identified_knowledge_base
from planer_bringup import realtime, realtime_evaluation
from planer_msgs.msg import SpindleSample
from planer_bringup.graph_runner import GraphError, NodeSpec, _Graph, rt_prefix, usable_rt_priority
from planer_bringup.graph_specs import cutting_graph_nodes
from planer_tools.progress import phase
from planer_tools.provenance import provenance
from spindle_control.controller_config import ControllerConfig

from benchlib import emit

RPM = 3000.0
RT_PRIORITY = 20            # SCHED_RR, as a machine runs its real-time loop (ros2_control: SCHED_FIFO 50)
MAX_NODE_RSS_MB = 500.0     # the memory bars of the launched graph: per node, and growth after the first minute
MAX_GROWTH_PCT = 5.0


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` [MB] (/proc/<pid>/status VmRSS)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except FileNotFoundError:
        pass
    return math.nan


def _specs(args, horizon: int, kb_path: str, truth_path: str, prio: int) -> list:
    plant = {"mode": "realtime", "surface_revs": args.surface_revs, "rpm": RPM, "imbalance_mass_g": 21.0,
             "truth_log_path": truth_path, "truth_log_s": 1.0}      # the log only for its deadline counters
    ctl = {"knowledge_base_path": kb_path, "cutterhead_mass_g": realtime.KB_MASS_G, "rpm": RPM,
           "horizon_samples": int(horizon), "watchdog_periods": args.watchdog_periods}
    if args.rearm_after_samples is not None:
        ctl["rearm_after_samples"] = args.rearm_after_samples
    return [NodeSpec("plant_sim", "spindle_plant", "plant_sim.spindle_plant_node:SpindlePlantNode", plant,
                     rt_priority=int(prio)),
            NodeSpec("spindle_control", "lqg_controller", "spindle_control.lqg_controller_node:LqgControllerNode",
                     ctl, rt_priority=int(prio))]


def _counters(plant: dict) -> dict:
    out = realtime_evaluation.plant_counters(plant)
    for k in ("latency_p50_us", "latency_p99_us"):
        if k in plant:
            out[k] = float(plant[k])
    return out


def _window(t_end_s, c0, c1, st0, st1, pids) -> dict:
    d = {k: c1[k] - c0[k] for k in realtime_evaluation.PLANT_STATUS_KEYS if k in c0 and k in c1}
    samples = d.get("samples_published", 0)
    answered = st1.samples_processed - st0.samples_processed
    rss = {name: round(rss_mb(pid), 1) for name, pid in pids.items()}
    w = {"t_end_s": round(t_end_s, 1), "samples": samples, **{k: v for k, v in d.items() if k != "samples_published"},
         "missed_deadlines": d.get("missed"),
         "predicted_fraction": round(d["predicted"] / samples, 5) if samples and "predicted" in d else None,
         "zero_fraction": round(d["zero"] / samples, 5) if samples and "zero" in d else None,
         "p50_us": c1.get("latency_p50_us"), "p99_us": c1.get("latency_p99_us"),
         "watchdog_trips": int(st1.watchdog_trips - st0.watchdog_trips), "rearms": int(st1.rearms - st0.rearms),
         "tracking_fraction": round((st1.tracking_samples - st0.tracking_samples) / answered, 4) if answered else None,
         "controller_mode": int(st1.mode), "last_fault_reason": st1.last_fault_reason,
         "load_avg_1min": round(os.getloadavg()[0], 2), "rss_mb_plant": rss["spindle_plant"],
         "rss_mb_controller": rss["lqg_controller"], "rss_mb": round(sum(rss.values()), 1)}
    w.pop("missed", None)
    return w


def soak(args, horizon: int, minutes: float, kb_path: str, label: str, prio: int) -> dict:
    """One soak run (plant and controller under SCHED_RR ``prio``, 0 = the default policy); per-window deltas
    and the totals."""
    with tempfile.TemporaryDirectory(prefix="planer-soak-") as tmp, \
            realtime.cpu_load(args.load, max_s=60.0 * minutes + 600.0):
        truth_path = os.path.join(tmp, "truth.npz")
        g = _Graph(_specs(args, horizon, kb_path, truth_path, prio), processes=True, progress=False, light=True,
                   log_dir=tmp)
        windows = []
        try:
            obs = g.observer
            obeyed = (SpindleSample.APPLIED_FRESH, SpindleSample.APPLIED_PREDICTED, SpindleSample.APPLIED_HELD)
            g.spin_until(lambda: obs.status is not None and obs.status.mode == obs.status.MODE_TRACKING
                         and obs.plant_reports > 0 and obs.applied_source in obeyed,
                         f"{label}: waiting for the loop to close (the driver applying the controller's voltages)", 120)
            obs.stop_samples()      # from here on the figures are the nodes' own counters
            # the plant reports at 1 Hz: the window opens with a report counted after the loop closed (the
            # one in flight may have been counted before it, with the start-up's zero periods and trips)
            reports = obs.plant_reports
            g.spin_until(lambda: obs.plant_reports >= reports + 2, f"{label}: waiting for the plant's report", 30)
            pids = {name: g.child(name).pid for name in ("spindle_plant", "lqg_controller")}
            total_s = 60.0 * minutes
            start = time.monotonic()
            with phase(f"soak {label}", int(round(total_s)), not args.quiet, "s") as bar:
                c0, st0 = _counters(obs.plant), obs.status
                while time.monotonic() - start < total_s - 1e-6:
                    w_end = min(start + total_s, time.monotonic() + args.window_s)
                    while time.monotonic() < w_end:
                        step_end = min(w_end, time.monotonic() + 1.0)
                        g.spin_until(lambda: time.monotonic() >= step_end, f"{label}: soaking", args.window_s + 60)
                        bar.set(int(time.monotonic() - start))
                    c1, st1 = _counters(obs.plant), obs.status
                    windows.append(_window(time.monotonic() - start, c0, c1, st0, st1, pids))
                    c0, st0 = c1, st1
                    w = windows[-1]
                    bar.postfix(f"predicted {w['predicted_fraction']}, zero {w.get('zero')}, "
                                f"trips {w['watchdog_trips']}, RSS {w['rss_mb']} MB")
            if g.stop("spindle_plant") != 0:
                raise GraphError(f"spindle_plant did not stop cleanly: {g.stderr_tail('spindle_plant')}")
            final = obs.status
        finally:
            g.close()
        deadline = None
        if os.path.exists(truth_path):
            _, plant = realtime.load_truth(truth_path)
            deadline = realtime_evaluation.deadline_block(plant, {"watchdog_trips": final.watchdog_trips,
                                                       "rearms": final.rearms})
    rss = [w["rss_mb"] for w in windows]

    def total(key):
        values = [w[key] for w in windows if w.get(key) is not None]
        return sum(values) if values else None
    samples = total("samples")
    return {"minutes": minutes, "horizon_samples": horizon, "load_processes": args.load,
            "rt_priority": prio, "windows": windows,
            "missed_deadlines_total": total("missed_deadlines"), "watchdog_trips_total": total("watchdog_trips"),
            "driver_watchdog_trips_total": total("driver_watchdog_trips"), "zero_total": total("zero"),
            "predicted_total": total("predicted"), "rearms_total": total("rearms"), "samples_total": samples,
            "predicted_fraction": (total("predicted") / samples) if samples and total("predicted") is not None
            else None,
            "tracking_fraction_min": min((w["tracking_fraction"] for w in windows
                                          if w["tracking_fraction"] is not None), default=None),
            "rss_growth_mb_first_to_last_window": round(rss[-1] - rss[0], 1) if rss else None,
            "rss_growth_mb_plant": round(windows[-1]["rss_mb_plant"] - windows[0]["rss_mb_plant"], 1)
            if windows else None,
            "rss_growth_mb_controller": round(windows[-1]["rss_mb_controller"] - windows[0]["rss_mb_controller"], 1)
            if windows else None,
            "deadline": deadline}


def graph_memory(minutes: float, window_s: float, quiet: bool) -> dict:
    """The launched machine graph for ``minutes``: each node's resident memory per window [MB], its peak, and
    its growth from the first minute's end to the last window [%]."""
    specs = cutting_graph_nodes(1000.0, 0, processes=True, corrector=True)
    with tempfile.TemporaryDirectory(prefix="planer-soak-graph-") as tmp:
        g = _Graph(specs, processes=True, progress=False, light=True, log_dir=tmp)
        try:
            identified = g.identify()
            pids = {spec.executable: child.pid for spec, child in zip(g.specs, g.children)}
            windows, total_s, start = [], 60.0 * minutes, time.monotonic()
            with phase("soak graph memory", int(round(total_s)), not quiet, "s") as bar:
                while time.monotonic() - start < total_s - 1e-6:
                    w_end = min(start + total_s, time.monotonic() + window_s)
                    while time.monotonic() < w_end:
                        step_end = min(w_end, time.monotonic() + 1.0)
                        g.spin_until(lambda: time.monotonic() >= step_end, "graph memory: running", window_s + 60)
                        bar.set(int(time.monotonic() - start))
                    windows.append({"t_end_s": round(time.monotonic() - start, 1),
                                    "rss_mb": {name: round(rss_mb(pid), 1) for name, pid in pids.items()}})
                    bar.postfix(f"RSS {round(sum(windows[-1]['rss_mb'].values()), 1)} MB")
            table_mm = g.observer.table_mm
        finally:
            g.close()
    first = next((w for w in windows if w["t_end_s"] >= 60.0 - 1e-6), windows[0])
    nodes = {}
    for name in pids:
        series = [w["rss_mb"][name] for w in windows]
        base = first["rss_mb"][name]
        growth = round(100.0 * (series[-1] - base) / base, 2) if base and math.isfinite(base) else None
        nodes[name] = {"rss_mb_first_minute": base, "rss_mb_peak": max(series), "rss_mb_last": series[-1],
                       "growth_pct_after_first_minute": growth,
                       "within_bars": bool(max(series) <= MAX_NODE_RSS_MB and growth is not None
                                           and growth <= MAX_GROWTH_PCT)}
    return {"minutes": minutes, "nodes": nodes, "windows": windows, "identify": identified,
            "table_mm_at_end": round(table_mm, 1), "bars": {"max_node_rss_mb": MAX_NODE_RSS_MB,
                                                            "max_growth_pct_after_first_minute": MAX_GROWTH_PCT}}


def _per_minute_ratio(run: dict, base: dict, key: str):
    a, b = run.get(key), base.get(key)
    if a is None or b is None or not run["minutes"] or not base["minutes"]:
        return None
    a, b = a / run["minutes"], b / base["minutes"]
    return round(a / b, 4) if b else None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=10.0, help="length of the main run [min]")
    p.add_argument("--window-s", type=float, default=60.0, help="window length [s]")
    p.add_argument("--load", type=int, default=2, help="CPU-bound busy processes beside the loop (default 2)")
    p.add_argument("--horizon", type=int, default=ControllerConfig.horizon_samples,
                   help="lqg_controller horizon_samples of the main run")
    p.add_argument("--baseline-minutes", type=float, default=2.0,
                   help="length of the horizon-0 comparison run [min] (0 = none)")
    p.add_argument("--watchdog-periods", type=int, default=5)
    p.add_argument("--rearm-after-samples", type=int, default=None,
                   help="controller re-arm policy (default: ControllerConfig's)")
    p.add_argument("--surface-revs", type=int, default=3, help="ground-truth cut every N revs (0 = off)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="P",
                   help="start the plant and the controller as chrt -r P (SCHED_RR; default: 20 where this user "
                        "may, else 0 = the default policy)")
    p.add_argument("--default-policy-minutes", type=float, default=2.0,
                   help="length of the comparison run at the default policy, horizon as the main run [min] "
                        "(0 = none; none when the main run is at the default policy)")
    p.add_argument("--graph-minutes", type=float, default=10.0,
                   help="length of the launched-graph memory run [min] (0 = none)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--out")
    args = p.parse_args(argv)
    for name in ("minutes", "window_s"):
        if not getattr(args, name) > 0:
            p.error(f"--{name.replace('_', '-')} must be > 0")
    if args.rt_priority is None:
        args.rt_priority = usable_rt_priority(RT_PRIORITY)
        if not args.rt_priority:
            print(f"soak: this user may not use SCHED_RR {RT_PRIORITY}: the loop runs at the default policy",
                  file=sys.stderr)
    elif args.rt_priority > 0:
        try:
            rt_prefix(args.rt_priority)
        except GraphError as err:
            p.error(f"--rt-priority {args.rt_priority}: {err}")
    if min(args.load, args.horizon, args.baseline_minutes, args.rt_priority, args.default_policy_minutes,
           args.graph_minutes) < 0:
        p.error("--load, --horizon, --baseline-minutes, --default-policy-minutes, --graph-minutes and --rt-priority "
                "must be >= 0")
    kb_path = identified_knowledge_base(f"/tmp/planer-soak-kb-{os.getpid()}.yaml", rpm=RPM)
    try:
        prio = args.rt_priority
        result = soak(args, args.horizon, args.minutes, kb_path, f"horizon {args.horizon}", prio)
        if args.baseline_minutes > 0:
            base = soak(args, 0, args.baseline_minutes, kb_path, "horizon 0 (baseline)", prio)
            result["baseline_horizon_0"] = base
            result["ratio_to_baseline_per_minute"] = {
                "watchdog_trips": _per_minute_ratio(result, base, "watchdog_trips_total"),
                "driver_watchdog_trips": _per_minute_ratio(result, base, "driver_watchdog_trips_total"),
                "zero_periods": _per_minute_ratio(result, base, "zero_total")}
        if prio and args.default_policy_minutes > 0:
            result["default_policy"] = soak(args, args.horizon, args.default_policy_minutes, kb_path,
                                            f"horizon {args.horizon}, default policy", 0)
    finally:
        os.unlink(kb_path)
    if args.graph_minutes > 0:
        result["graph_memory"] = graph_memory(args.graph_minutes, args.window_s, args.quiet)
    emit({"soak": result, "provenance": provenance()}, args.out, indent=2)


if __name__ == "__main__":
    main()
