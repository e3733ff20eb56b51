"""Soak (not a unit test): closed loop at 1 kHz real time for 10 minutes; per-minute missed deadlines,
sample-to-command latency percentiles and resident memory, to show neither grows; and how much of the
time the loop is closed: watchdog trips and re-arms per window (a scheduling stall trips the 5-period
watchdog, the controller re-arms after ``rearm_after_samples`` good samples) and the fraction of the
samples answered in ``tracking``.

spindle_plant (real-time mode) + lqg_controller (gains from identification on the simulated rig) +
a latency probe, one process. Run: `make soak` or `tools/with-env python bench/soak.py --minutes 10`.
"""
import argparse
import gc
import os
import sys
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

from bench_controller_node import LatencyProbe, identified_knowledge_base
from planer_tools.node_main import freeze_start_up_objects
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode

from benchlib import emit


class GapProbe(LatencyProbe):
    """The latency probe, also recording the wall time between consecutive samples (same subscription)."""

    def __init__(self, context):
        self.gaps, self._last_t = [], None
        super().__init__(context)

    def _on_sample(self, s):
        now = time.perf_counter()
        if self._last_t is not None:
            self.gaps.append(now - self._last_t)
        self._last_t = now
        self.sample_t[s.sample_index] = now


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--window-s", type=float, default=60.0)
    p.add_argument("--watchdog-periods", type=int, default=5)
    p.add_argument("--rearm-after-samples", type=int, default=None,
                   help="controller re-arm policy (default: ControllerConfig's)")
    p.add_argument("--surface-revs", type=int, default=3, help="ground-truth cut every N revs (0 = off)")
    p.add_argument("--out")
    args = p.parse_args(argv)
    kb_path = identified_knowledge_base(f"/tmp/planer-soak-kb-{os.getpid()}.yaml")
    context = Context()
    rclpy.init(context=context, domain_id=10 + (os.getpid() + 71) % 90)
    plant = SpindlePlantNode(context=context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("surface_revs", value=args.surface_revs),
        Parameter("rpm", value=3000.0), Parameter("imbalance_mass_g", value=21.0)])
    ctl = LqgControllerNode(context=context, parameter_overrides=[
        Parameter("knowledge_base_path", value=kb_path), Parameter("rpm", value=3000.0),
        Parameter("watchdog_periods", value=args.watchdog_periods)] + (
        [] if args.rearm_after_samples is None else
        [Parameter("rearm_after_samples", value=args.rearm_after_samples)]))
    probe = GapProbe(context)
    gaps = probe.gaps
    nodes = [plant, ctl, probe, RunoutReferenceNode(context=context)]
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    gc_pauses = []     # (generation, seconds) of every collection in the loop
    gc_t0 = [0.0]

    def on_gc(phase, info):
        if phase == "start":
            gc_t0[0] = time.perf_counter()
        else:
            gc_pauses.append((info["generation"], time.perf_counter() - gc_t0[0]))
    freeze_start_up_objects()   # as every node executable does: fewer long gen-2 pauses in the loop
    gc.callbacks.append(on_gc)
    windows = []
    end = time.monotonic() + 60.0 * args.minutes
    while time.monotonic() < end:
        w_end = min(end, time.monotonic() + args.window_s)
        missed0, samples0 = plant.missed, plant.samples_published
        st0 = ctl.controller.status()
        probe.latency_s.clear()
        gaps.clear()
        gc_pauses.clear()
        while time.monotonic() < w_end:
            executor.spin_once(timeout_sec=0.05)
        lat = np.asarray(probe.latency_s) * 1e6
        probe.sample_t.clear()
        st = ctl.controller.status()
        answered = st.samples_processed - st0.samples_processed
        w = {"t_end_s": round(60.0 * args.minutes - (end - time.monotonic()), 1),
             "samples": plant.samples_published - samples0, "missed_deadlines": plant.missed - missed0,
             "p50_us": round(float(np.percentile(lat, 50)), 1) if lat.size else None,
             "p99_us": round(float(np.percentile(lat, 99)), 1) if lat.size else None,
             "max_sample_gap_ms": round(1e3 * max(gaps), 2) if gaps else None,
             "gaps_over_5_periods": int(sum(g > 5e-3 for g in gaps)),
             "gc_collections": len(gc_pauses), "gc_pauses_over_1ms": sum(d > 1e-3 for _, d in gc_pauses),
             "gc_max_ms": round(1e3 * max((d for _, d in gc_pauses), default=0.0), 2),
             "load_avg_1min": round(os.getloadavg()[0], 2),
             "rss_mb": round(rss_mb(), 1), "controller_mode": str(st.mode), "last_fault_reason": st.last_fault_reason,
             "watchdog_trips": st.watchdog_trips - st0.watchdog_trips, "rearms": st.rearms - st0.rearms,
             "tracking_fraction": (round((st.tracking_samples - st0.tracking_samples) / answered, 4)
                                   if answered else None)}
        windows.append(w)
        print(f"soak: {w}", file=sys.stderr, flush=True)
    gc.callbacks.remove(on_gc)
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    context.try_shutdown()
    os.unlink(kb_path)
    rss = [w["rss_mb"] for w in windows]
    result = {"soak": {"minutes": args.minutes, "windows": windows,
                       "missed_deadlines_total": sum(w["missed_deadlines"] for w in windows),
                       "watchdog_trips_total": sum(w["watchdog_trips"] for w in windows),
                       "rearms_total": sum(w["rearms"] for w in windows),
                       "tracking_fraction_min": min((w["tracking_fraction"] for w in windows
                                                     if w["tracking_fraction"] is not None), default=None),
                       "rss_growth_mb_first_to_last_window": round(rss[-1] - rss[0], 1) if rss else None}}
    emit(result, args.out, indent=2)


if __name__ == "__main__":
    main()
