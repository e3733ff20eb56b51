"""docs/driver.md's example hardware interface, copied from the document into a file and run under the driver
node (spindle_plant, every driver parameter at its default) with lqg_controller and runout_reference at
theirs: Identify succeeds and the knives' tracking error (eq. 8.2, ``evaluation.pulse_errors``) is below
1.5 %, judged on the example plant's own noise-free state at its sub-steps (what the knives cut), not on
its probes.  Also: the interface's parameters are declared
read-only on the node, and a rig interface is refused lock-step with a message saying so.
"""
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_bringup.evaluation import pulse_errors
from plant_sim.driver_core import DriverParameterError
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.reference import CUTTERHEAD_RATIO, RunoutReference
from spindle_control.runout_reference_node import RunoutReferenceNode

pytestmark = pytest.mark.graph

ROOT = Path(__file__).resolve().parents[1]


def _example_source() -> str:
    text = (ROOT / "docs" / "driver.md").read_text()
    block = re.search(r"## A complete example.*?```python\n(.*?)```", text, re.S)
    assert block, "docs/driver.md has no python block under '## A complete example'"
    return block.group(1)


@pytest.fixture
def example_module(tmp_path, monkeypatch):
    (tmp_path / "example_rig.py").write_text(_example_source())
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "example_rig"
    sys.modules.pop("example_rig", None)


def test_the_documented_example_is_at_most_60_lines():
    assert len(_example_source().strip().splitlines()) <= 60


class _Truth:
    """The example plant's noise-free state at each of its sub-steps, from the voltages it was written."""

    def __init__(self, rig):
        self.rig, self.rows = rig, []
        write = rig.write
        rig.write = lambda vb, vd: (self._record(rig.x.copy(), rig.k, 0.5 * (vd - vb)), write(vb, vd))

    def _record(self, x, k, u):
        rig, n = self.rig, self.rig_sub
        for j in range(1, n + 1):
            x = rig.ad @ x + rig.bd[:, 0] * u
            self.rows.append((rig.turns0 + (k + j / n) * rig.turns_per_period, x[0]))

    def record(self, last_rows):
        t = np.array(self.rows[-last_rows:])
        revs = np.floor(t[:, 0]).astype(int)
        return {"angle_rad": 2.0 * math.pi * (t[:, 0] - revs), "revolution": revs,
                "cutterhead_um": CUTTERHEAD_RATIO * t[:, 1]}


def test_the_documented_example_identifies_and_tracks_below_1_5_pct(ros_context, spin_nodes, wait_for, identify_call,
                                                                     example_module):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("hardware_interface", value=f"{example_module}:SecondOrderRig")])
    rig = plant.hardware
    assert type(rig).__name__ == "SecondOrderRig" and plant.machine is None
    assert plant.describe_parameter("natural_hz").read_only and plant.describe_parameter("hardware_interface").read_only
    truth = _Truth(rig)
    truth.rig_sub = sys.modules[example_module].SUB
    ctl = LqgControllerNode(context=ros_context)
    ref_node = RunoutReferenceNode(context=ros_context)
    watcher = Node("watcher", context=ros_context)
    spin_nodes(plant, ctl, ref_node, watcher)
    call = identify_call(watcher)
    wait_for(call.ready, what="the Identify action")
    wait_for(lambda: plant.samples_published > 100, timeout_s=30, what="the loop closing")
    call.send()
    wait_for(call.done, timeout_s=180, what="identification")
    res = call.result()
    assert res.success, res.message
    assert res.fit_pct > 90.0
    start = plant.samples_published
    wait_for(lambda: plant.samples_published > start + 5000, timeout_s=120, what="5 s of tracking")
    assert ctl.controller.status().reference_revision >= 1
    p = {n: ref_node.get_parameter(n).value for n in ("runouts_um", "knife_positions_counts", "reference_knife")}
    reference = RunoutReference(runout_um=tuple(p["runouts_um"]),
                                knife_position_counts=tuple(p["knife_positions_counts"]),
                                reference_knife=p["reference_knife"])
    out = pulse_errors(truth.record(3000 * truth.rig_sub), reference)        # the last 3 s
    assert out["revolutions_measured"] >= 100
    assert out["average_error_pct"] < 1.5, out
    c = plant.counters()
    assert c["samples_published"] > 10000 and c["clamped_commands"] == 0 and c["driver_watchdog_trips"] == 0


RIG_ONLY = """
from plant_sim.hardware_interface import HardwareInterface


class RigOnly(HardwareInterface):
    def __init__(self, period_s):
        self.period_s = period_s
"""


def test_a_rig_interface_is_refused_lock_step_and_a_bad_entry_point_is_named(ros_context, tmp_path, monkeypatch):
    (tmp_path / "rig_only.py").write_text(RIG_ONLY)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(DriverParameterError, match="lock-step needs a simulated interface"):
        SpindlePlantNode(context=ros_context,
                         parameter_overrides=[Parameter("hardware_interface", value="rig_only:RigOnly")])
    with pytest.raises(DriverParameterError, match="expected 'package.module:Class'"):
        SpindlePlantNode(context=ros_context, parameter_overrides=[Parameter("hardware_interface", value="nonsense")])
    with pytest.raises(DriverParameterError, match="is not a plant_sim.hardware_interface.HardwareInterface"):
        SpindlePlantNode(context=ros_context, parameter_overrides=[
            Parameter("hardware_interface", value="plant_sim.machine:SimulatedSpindle")])
    sys.modules.pop("rig_only", None)
