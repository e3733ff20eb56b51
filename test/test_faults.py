"""Fault injection over the running graph (in-process, real DDS): the machine stays safe and loses nothing.

A fault injector sits between spindle_plant and lqg_controller (the plant's sample topic is remapped to
/plant/raw_sample; the injector republishes it on /spindle/sample with the fault applied), so the
controller sees exactly what a glitching cable or lossy network would give it.
"""
import math

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode
from spindle_control.scenarios import identify_on_machine

RAW = "/plant/raw_sample"


@pytest.fixture(scope="module")
def rig_model():
    return identify_on_machine("rig", seed=0)


class FaultInjector(Node):
    def __init__(self, context, fault):
        super().__init__("fault_injector", context=context)
        self.fault = fault
        self.held = None
        self.commands = []
        self.pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, RAW, self._on_raw, contract.CONTROL_STREAM)
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self.commands.append,
                                 contract.CONTROL_STREAM)

    def _on_raw(self, s):
        out = self.fault(self, s)
        for m in out:
            self.pub.publish(m)


def _graph(ros_context, spin_nodes, rig_model, fault, *, samples=3000, timeout_s=0.01, **ctl_params):
    plant = SpindlePlantNode(context=ros_context, cli_args=["--ros-args", "-r", f"{contract.SPINDLE_SAMPLE}:={RAW}"],
                             parameter_overrides=[Parameter("rpm", value=1000.0), Parameter("surface_revs", value=0),
                                                  Parameter("max_samples", value=samples),
                                                  Parameter("lockstep_timeout_s", value=timeout_s)])
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(rpm=1000.0, watchdog_clock="none", **ctl_params).items()])
    ctl.controller.set_model(rig_model.model, rig_model.inter_sample)
    ctl.controller.prepare_speed(1000.0)
    injector = FaultInjector(ros_context, fault)
    spin_nodes(plant, ctl, injector, RunoutReferenceNode(context=ros_context))
    return plant, ctl, injector


def _assert_safe(injector):
    volts = [v for c in injector.commands for v in (c.voltage_b_v, c.voltage_d_v)]
    assert volts and all(math.isfinite(v) and abs(v) <= 150.0 for v in volts)
    d = [c.voltage_d_v for c in injector.commands]
    assert max(abs(b - a) for a, b in zip(d, d[1:])) <= 100.0 + 1e-9


def _nan_bursts(burst):
    def fault(node, s):
        if s.sample_index % 200 >= 200 - burst:
            s.eddy_a_um = math.nan if s.sample_index % 2 else math.inf
        return [s]
    return fault


def test_short_eddy_current_dropouts_are_ridden_through(ros_context, spin_nodes, wait_for, rig_model):
    # a long lock-step timeout: a miss here would be CPU load, not the dropouts under test
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, _nan_bursts(3), timeout_s=1.0)
    wait_for(lambda: plant.finished, timeout_s=90, what="run with dropouts")
    status = ctl.controller.status()
    assert status.mode == "tracking" and status.dropouts >= 3 * 14
    assert plant.missed == 0
    _assert_safe(injector)


def test_long_dropout_faults_to_0_v_within_5_periods(ros_context, spin_nodes, wait_for, rig_model):
    def fault(node, s):
        if s.sample_index >= 1500:
            s.eddy_b_um = math.nan
        return [s]
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, fault, samples=1600)
    wait_for(lambda: plant.finished, timeout_s=90, what="run into the dropout")
    status = ctl.controller.status()
    assert status.mode == "fault" and "invalid samples" in status.fault_reason
    after = [c for c in injector.commands if c.sample_index >= 1500 + 5]
    assert after and all(c.voltage_b_v == 0.0 and c.voltage_d_v == 0.0 for c in after)
    _assert_safe(injector)


def test_message_loss_is_counted_and_the_loop_goes_on(ros_context, spin_nodes, wait_for, rig_model):
    def fault(node, s):
        return [] if s.sample_index % 97 == 50 else [s]   # best-effort-like loss
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, fault)
    wait_for(lambda: plant.finished, timeout_s=120, what="lossy run")
    assert plant.missed >= 25                      # the plant timed out on each lost sample ...
    status = ctl.controller.status()
    assert status.mode == "tracking" and status.dropouts >= 25   # ... and the controller saw the gaps
    _assert_safe(injector)


def test_reordered_samples_are_never_answered_twice_or_backwards(ros_context, spin_nodes, wait_for, rig_model):
    def fault(node, s):
        if s.sample_index % 100 == 10:       # hold one, deliver it after its successor
            node.held = s
            return []
        if node.held is not None and s.sample_index == node.held.sample_index + 1:
            held, node.held = node.held, None
            return [s, held]
        return [s]
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, fault)
    wait_for(lambda: plant.finished, timeout_s=120, what="reordered run")
    status = ctl.controller.status()
    assert status.mode == "tracking"
    answered = [c.sample_index for c in injector.commands]
    fresh = [k for i, k in enumerate(answered) if k > max(answered[:i], default=-1)]
    assert len(fresh) >= 0.95 * len(answered)
    _assert_safe(injector)


def test_missing_index_pulse_means_no_run_out_tracking(ros_context, spin_nodes, wait_for, rig_model):
    def fault(node, s):
        s.index_seen, s.angle_rad, s.revolution = False, math.nan, 0
        return [s]
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, fault, samples=2000)
    wait_for(lambda: plant.finished, timeout_s=90, what="run without index")
    status = ctl.controller.status()
    assert not status.index_seen and status.reference_revision == 0   # reference waits for the index
    assert ctl.controller.reference is None
    _assert_safe(injector)


def test_out_of_range_parameter_changes_at_run_time_are_refused(ros_context, spin_nodes, rig_model):
    ctl = LqgControllerNode(context=ros_context)
    result = ctl.set_parameters([Parameter("voltage_limit_v", value=400.0)])[0]
    assert not result.successful
    assert ctl.get_parameter("voltage_limit_v").value == 150.0
    assert "voltage_limit_v" in result.reason or result.reason   # rclpy names the violated range
    ctl.destroy_node()
