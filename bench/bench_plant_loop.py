"""Lock-step round trips per second between spindle_plant and a trivial controller (zero_controller).

One process (both nodes on one EventsExecutor) and two processes (zero_controller as its own
process over Fast DDS on loopback), at 1 kHz and 10 kHz control rates. Reported as round trips
per second and as multiples of real time (round trips/s divided by the control rate). The
baseline in the same run is the plant core stepping alone (no DDS), so the ratio shows what
the ROS transport costs.
"""
import argparse
import os
import subprocess
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode

from benchlib import emit

DOMAIN = 10 + (os.getpid() + 41) % 90


def _spin_until(executor, done, timeout_s):
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def lockstep(rate_hz: float, samples: int, processes: int) -> dict:
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    child = None
    try:
        plant = SpindlePlantNode(context=context, parameter_overrides=[
            Parameter("control_rate_hz", value=rate_hz), Parameter("max_samples", value=samples),
            Parameter("surface_revs", value=0), Parameter("feed_every_samples", value=10)])
        executor = EventsExecutor(context=context)
        executor.add_node(plant)
        nodes = [plant]
        if processes == 1:
            nodes.append(ZeroControllerNode(context=context))
            executor.add_node(nodes[-1])
        else:
            env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
            child = subprocess.Popen(["zero_controller"], env=env)
        _spin_until(executor, lambda: plant.samples_published > 0, 30)
        start = time.perf_counter()
        first = plant.samples_published
        _spin_until(executor, lambda: plant.finished, 300)
        elapsed = time.perf_counter() - start
        trips, missed = plant.samples_published - first, plant.missed   # before destroy_node drops the driver core
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        per_s = trips / elapsed
        return {"control_rate_hz": rate_hz, "processes": processes, "round_trips": trips,
                "round_trips_per_s": round(per_s, 1), "x_real_time": round(per_s / rate_hz, 2),
                "round_trip_us": round(1e6 / per_s, 1), "missed": missed}
    finally:
        if child is not None:
            child.terminate()
            child.wait(timeout=10)
        context.try_shutdown()


def plant_core(rate_hz: float, samples: int) -> dict:
    machine = SimulatedSpindle(SpindleConfig(control_period_s=1.0 / rate_hz), seed=0)
    start = time.perf_counter()
    for _ in range(samples):
        machine.step(0.0, 0.0)
    per_s = samples / (time.perf_counter() - start)
    return {"control_rate_hz": rate_hz, "steps_per_s": round(per_s, 1), "x_real_time": round(per_s / rate_hz, 2),
            "step_us": round(1e6 / per_s, 2)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--samples", type=int, default=20000)
    p.add_argument("--out")
    args = p.parse_args(argv)
    results = {"lockstep": [], "plant_core": []}
    for rate in (1000.0, 10000.0):
        core = plant_core(rate, args.samples)
        results["plant_core"].append(core)
        for processes in (1, 2):
            r = lockstep(rate, args.samples, processes)
            r["ratio_vs_plant_core"] = round(r["round_trips_per_s"] / core["steps_per_s"], 3)
            results["lockstep"].append(r)
            print(f"lock-step {rate:g} Hz, {processes} process(es): {r['round_trips_per_s']:.0f} round trips/s "
                  f"= {r['x_real_time']}x real time", file=sys.stderr)
    emit(results, args.out, indent=2)


if __name__ == "__main__":
    main()
