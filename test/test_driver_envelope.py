"""spindle_plant bounds whatever a commander sends, in amplitude and in time: a 5 V command with +inf at
horizon entry 10, or a 5000-entry horizon, and then silence.  Before the envelope: 105 V applied after the
+inf entry, and 2,500 and more predicted periods after the 5000-entry horizon."""
import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode

pytestmark = pytest.mark.graph

ANSWERED = 20          # the commander answers samples 0..19, then stops


class Commander(Node):
    def __init__(self, context, horizon_d_v):
        super().__init__("odd_commander", context=context)
        self.horizon_d_v = horizon_d_v
        self.samples, self.diagnostics = [], []
        self.pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._answer, contract.CONTROL_STREAM)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self.diagnostics.append, 100)

    def _answer(self, s):
        self.samples.append(s)
        if s.sample_index < ANSWERED:
            self.pub.publish(ActuatorCommand(
                sample_index=s.sample_index, voltage_b_v=-5.0, voltage_d_v=5.0, speed_rpm=s.spindle_speed_rpm,
                commander=self.get_fully_qualified_name(), horizon_voltage_d_v=self.horizon_d_v,
                horizon_voltage_b_v=[-v for v in self.horizon_d_v]))


def _run(ros_context, spin_nodes, wait_for, horizon_d_v, periods):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("surface_revs", value=0), Parameter("lockstep_timeout_s", value=0.002),
        Parameter("max_samples", value=periods)])
    cmd = Commander(ros_context, horizon_d_v)
    spin_nodes(plant, cmd)
    wait_for(lambda: plant.finished, timeout_s=120, what=f"{periods} samples")
    applied = [max(abs(s.applied_voltage_b_v), abs(s.applied_voltage_d_v)) for s in cmd.samples]
    return plant, cmd, applied


def test_an_infinite_horizon_entry_is_refused_and_only_the_finite_voltages_applied(ros_context, spin_nodes,
                                                                                  wait_for):
    horizon = [5.0] * 50
    horizon[10] = math.inf
    plant, cmd, applied = _run(ros_context, spin_nodes, wait_for, horizon, 200)
    assert max(applied) <= 5.0 and applied[ANSWERED] == 5.0     # the commander's finite voltages, never more
    c = plant.counters()
    assert c["horizons_refused"] == ANSWERED and c["predicted"] == 0 and c["zero"] > 100
    wait_for(lambda: any(s.level == s.WARN and "horizon_voltage_b_v[10] = -inf" in s.message
                         for d in cmd.diagnostics for s in d.status if s.name.startswith("spindle_plant")),
             timeout_s=5, what="the refusal on /diagnostics at WARN")


def test_a_5000_entry_horizon_is_cut_at_max_horizon_periods(ros_context, spin_nodes, wait_for):
    plant, cmd, applied = _run(ros_context, spin_nodes, wait_for, [5.0] * 5000, 600)
    cap = plant.get_parameter("max_horizon_periods").value
    c = plant.counters()
    assert cap == 300 and c["horizons_cut"] == ANSWERED
    # the last command's horizon covers exactly `cap` periods (an answer later than the 2 ms lock-step timeout
    # makes one more period predicted from an earlier command: counted apart)
    last = [s for s in cmd.samples if s.applied_source == SpindleSample.APPLIED_PREDICTED
            and s.applied_command_index == ANSWERED - 1]
    assert len(last) == cap and c["predicted"] >= cap and c["zero"] >= 600 - c["predicted"] - ANSWERED - 1
    assert max(applied) <= 5.0
    assert all(s.applied_source == SpindleSample.APPLIED_ZERO for s in cmd.samples[ANSWERED + cap + 2:])
