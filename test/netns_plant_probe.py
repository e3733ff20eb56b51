"""Run spindle_plant in lock-step until max_samples and print its counters and timing as JSON.

Used by test_across_hosts.py inside a network namespace (a separate test host).
"""
import json
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

from plant_sim.spindle_plant_node import SpindlePlantNode


def main():
    samples = int(sys.argv[1])
    rclpy.init()
    plant = SpindlePlantNode(parameter_overrides=[Parameter("max_samples", value=samples),
                                                  Parameter("surface_revs", value=0),
                                                  Parameter("lockstep_timeout_s", value=0.5)])
    executor = EventsExecutor()
    executor.add_node(plant)
    deadline = time.monotonic() + 60
    while plant.samples_published == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    start = time.perf_counter()
    first = plant.samples_published
    while not plant.finished and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    elapsed = time.perf_counter() - start
    result = dict(plant.counters(), elapsed_s=elapsed, round_trips=plant.samples_published - first,
                  finished=plant.finished)
    executor.shutdown()
    plant.destroy_node()
    rclpy.shutdown()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
