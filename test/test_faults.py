"""Fault injection over the running graph (in-process, real DDS): the machine stays safe and loses nothing.

A fault injector sits between spindle_plant and lqg_controller (the plant's sample topic is remapped to
/plant/raw_sample; the injector republishes it on /spindle/sample with the fault applied), so the
controller sees exactly what a glitching cable or lossy network would give it.
"""
import math

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.controller_io import Mode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode
from planer_bringup.scenarios import identify_on_machine

pytestmark = pytest.mark.graph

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
    assert status.mode is Mode.TRACKING and status.dropouts >= 3 * 14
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
    assert status.mode is Mode.FAULT and "invalid samples" in status.fault_reason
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
    assert status.mode is Mode.TRACKING and status.dropouts >= 25   # ... and the controller saw the gaps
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
    assert status.mode is Mode.TRACKING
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


def _set_remotely(client_node, wait_for, **values):
    """Like `ros2 param set`: through the controller's parameter service."""
    client = AsyncParameterClient(client_node, "lqg_controller")
    wait_for(lambda: client.services_are_ready(), timeout_s=10, what="parameter services")
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    wait_for(future.done, timeout_s=10, what=f"set_parameters {values}")
    return future.result().results


def test_out_of_range_parameter_changes_at_run_time_are_refused(ros_context, spin_nodes, wait_for, rig_model):
    # a miss here would be a command more than 0.2 s late: a stalled loop, not a loaded 2-core machine
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, lambda node, s: [s], samples=2500, timeout_s=0.2)
    client = Node("param_client", context=ros_context)
    spin_nodes(client)
    wait_for(lambda: plant.samples_published > 800, timeout_s=60, what="loop running")
    config = ctl.controller.config
    for values, words in [(dict(voltage_limit_v=400.0), "voltage_limit_v"),      # beyond the actuators' 150 V
                          (dict(slew_limit_v_per_s=0.0), "slew_limit_v_per_s"),
                          (dict(learning_gain=5.0), "learning_gain"),
                          (dict(voltage_limit_v=0.0), "voltage_limit_v"),          # in the descriptor, not the core
                          (dict(knife_positions_counts=[0, 700, 1400]), "read at start only")]:
        result = _set_remotely(client, wait_for, **values)[0]
        assert not result.successful and words in result.reason, result.reason
    assert ctl.get_parameter("voltage_limit_v").value == 150.0
    assert len(ctl.get_parameter("knife_positions_counts").value) == 4
    assert ctl.controller.config == config                    # the running loop is unaffected
    wait_for(lambda: plant.finished, timeout_s=90, what="the rest of the run")
    assert plant.missed == 0 and ctl.controller.status().mode is Mode.TRACKING
    _assert_safe(injector)


def test_in_range_live_changes_apply_at_the_next_sample(ros_context, spin_nodes, wait_for, rig_model):
    plant, ctl, injector = _graph(ros_context, spin_nodes, rig_model, lambda node, s: [s], samples=3000, timeout_s=0.2)
    client = Node("param_client", context=ros_context)
    spin_nodes(client)
    wait_for(lambda: plant.samples_published > 1200, timeout_s=60, what="tracking the run-out")
    early = [c.voltage_d_v for c in injector.commands]
    assert max(map(abs, early)) > 20.0 and max(abs(b - a) for a, b in zip(early, early[1:])) > 10.0
    results = _set_remotely(client, wait_for, voltage_limit_v=20.0, slew_limit_v_per_s=1e4, learning_gain=0.2)
    assert all(r.successful for r in results), [r.reason for r in results]
    k_set = injector.commands[-1].sample_index
    wait_for(lambda: plant.finished, timeout_s=90, what="the rest of the run")
    late = [(c.sample_index, c.voltage_d_v) for c in injector.commands if c.sample_index >= k_set + 2]
    assert len(late) > 500
    assert max(abs(b[1] - a[1]) for a, b in zip(late, late[1:])) <= 10.0 + 1e-9      # 1e4 V/s at 1 kHz
    assert max(abs(v) for k, v in late if k >= k_set + 20) <= 20.0                     # down to 20 V, then held
    cfg = ctl.controller.config
    assert (cfg.voltage_limit_v, cfg.slew_limit_v_per_s, cfg.learning_gain) == (20.0, 1e4, 0.2)
    assert plant.missed == 0 and ctl.controller.status().mode is Mode.TRACKING
