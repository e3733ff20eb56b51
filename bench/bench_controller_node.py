"""Sample-to-command latency through lqg_controller at 1 kHz real time (spindle_plant in real-time mode).

A probe node on the same executor timestamps each SpindleSample and the ActuatorCommand that answers
it; latency = command arrival - sample arrival, so it covers the controller node's callback, the
core step and both DDS hops. Controller in the same process (EventsExecutor) and in its own
process (its command then crosses processes; the probe sits with the plant). The model comes from
identification on the simulated rig (core, before the run). Baseline in the same run: the core
step alone (SpindleController.update).
"""
import argparse
import os
import subprocess
import sys
import time

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from planer_tools.node_main import freeze_start_up_objects
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
from planer_bringup import realtime
from planer_bringup.scenarios import identify_on_machine

from benchlib import emit

DOMAIN = 10 + (os.getpid() + 57) % 90


class LatencyProbe(Node):
    def __init__(self, context):
        super().__init__("latency_probe", context=context)
        self.sample_t, self.latency_s = {}, []
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM)
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self._on_command, contract.CONTROL_STREAM)

    def _on_sample(self, s):
        self.sample_t[s.sample_index] = time.perf_counter()

    def _on_command(self, c):
        t0 = self.sample_t.pop(c.sample_index, None)
        if t0 is not None:
            self.latency_s.append(time.perf_counter() - t0)


def identified_knowledge_base(path: str, rpm: float = 3000.0) -> str:
    """Identify the simulated rig (core, sine sweep) and store the gains where lqg_controller loads them."""
    return realtime.save_gains(identify_on_machine("rig", seed=0), path, rpm)


def _percentiles_us(values):
    a = np.asarray(values) * 1e6
    return {"p50_us": round(float(np.percentile(a, 50)), 1), "p99_us": round(float(np.percentile(a, 99)), 1),
            "max_us": round(float(a.max()), 1), "count": int(a.size)}


def run(processes: int, seconds: float, kb_path: str) -> dict:
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    child = None
    try:
        params = [Parameter("mode", value="realtime"), Parameter("surface_revs", value=0),
                  Parameter("max_samples", value=int(seconds * 1000) + 500)]
        plant = SpindlePlantNode(context=context, parameter_overrides=params)
        probe = LatencyProbe(context)
        executor = EventsExecutor(context=context)
        nodes = [plant, probe]
        ctl_params = {"knowledge_base_path": kb_path, "rpm": 3000.0}
        if processes == 1:
            nodes.append(LqgControllerNode(context=context, parameter_overrides=[
                Parameter(k, value=v) for k, v in ctl_params.items()]))
        else:
            args = [a for k, v in ctl_params.items() for a in ("-p", f"{k}:={v}")]
            child = subprocess.Popen(["lqg_controller", "--ros-args", *args],
                                     env=dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN)))
        for node in nodes:
            executor.add_node(node)
        freeze_start_up_objects()   # as every node executable does (planer_tools.node_main)
        end = time.monotonic() + seconds + 30
        while not plant.finished and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        warm = probe.latency_s[500:]      # skip start-up (discovery, first revolutions)
        c = plant.deadline_counters()
        result = dict(_percentiles_us(warm), processes=processes, missed_deadlines=plant.missed,
                      samples=plant.samples_published,
                      periods={k: c[k] for k in ("fresh", "predicted", "held", "zero")})   # what each period got
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        return result
    finally:
        if child is not None:
            child.terminate()
            child.wait(timeout=10)
        context.try_shutdown()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--out")
    args = p.parse_args(argv)
    kb_path = identified_knowledge_base(f"/tmp/planer-bench-kb-{os.getpid()}.yaml")
    results = {"node_latency": [run(1, args.seconds, kb_path), run(2, args.seconds, kb_path)]}
    os.unlink(kb_path)
    for r in results["node_latency"]:
        print(f"{r['processes']} process(es): p50 {r['p50_us']} us, p99 {r['p99_us']} us, "
              f"missed deadlines {r['missed_deadlines']}", file=sys.stderr)
    emit(results, args.out, indent=2)


if __name__ == "__main__":
    main()
