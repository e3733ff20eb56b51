"""lqg_controller as a managed node, over its real lifecycle services (in-process, real DDS).

With autostart false it starts unconfigured and answers every sample with 0 V (the lock-step plant never
waits in vain); configure + activate make it track; deactivate ramps to 0 V through the slew limit; a latched
fault (rearm_after_samples 0) is cleared by deactivate + activate.  planer-lifecycle: test_lifecycle_cli.py.
"""
import math
import time

import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from rclpy.parameter import Parameter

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


class Operator(Node):
    """The lifecycle services' client; watches the commands; optionally relays the samples with a fault."""

    def __init__(self, context, fault=None):
        super().__init__("lifecycle_operator", context=context)
        self.commands = []
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self.commands.append,
                                 contract.CONTROL_STREAM)
        self.get_state = self.create_client(GetState, "/lqg_controller/get_state")
        self.change_state = self.create_client(ChangeState, "/lqg_controller/change_state")
        if fault is not None:
            self.fault = fault
            self.pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
            self.create_subscription(SpindleSample, RAW, lambda s: self.pub.publish(self.fault(s)),
                                     contract.CONTROL_STREAM)


def _graph(ros_context, spin_nodes, fault=None, **ctl_params):
    remap = ["--ros-args", "-r", f"{contract.SPINDLE_SAMPLE}:={RAW}"] if fault is not None else None
    plant = SpindlePlantNode(context=ros_context, cli_args=remap, parameter_overrides=[
        Parameter("rpm", value=1000.0), Parameter("surface_revs", value=0),
        Parameter("lockstep_timeout_s", value=1.0)])
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in ({"rpm": 1000.0, "watchdog_clock": "none", "autostart": False}
                                              | ctl_params).items()])
    op = Operator(ros_context, fault)
    spin_nodes(plant, ctl, op, RunoutReferenceNode(context=ros_context))
    return plant, ctl, op


def _call(op, wait_for, client, request):
    wait_for(client.service_is_ready, what=f"{client.srv_name}")
    future = client.call_async(request)
    wait_for(future.done, timeout_s=10, what=f"answer of {client.srv_name}")
    return future.result()


def _state(op, wait_for) -> str:
    return _call(op, wait_for, op.get_state, GetState.Request()).current_state.label


def _transition(op, wait_for, label: str) -> bool:
    return _call(op, wait_for, op.change_state, ChangeState.Request(transition=Transition(label=label))).success


def _more_samples(plant, wait_for, n: int, what: str):
    start = plant.samples_published
    wait_for(lambda: plant.samples_published >= start + n, timeout_s=120, what=what)


def _zero(commands) -> bool:
    return bool(commands) and all(c.voltage_b_v == 0.0 and c.voltage_d_v == 0.0 for c in commands)


def _assert_rated_and_slew_limited(commands):
    volts = [v for c in commands for v in (c.voltage_b_v, c.voltage_d_v)]
    assert volts and all(math.isfinite(v) and abs(v) <= 150.0 for v in volts)
    d = [c.voltage_d_v for c in commands]
    assert max(abs(b - a) for a, b in zip(d, d[1:])) <= 100.0 + 1e-9     # 1e5 V/s at 1 kHz


def test_unconfigured_and_inactive_answer_0_v_and_configure_activate_tracks(ros_context, spin_nodes, wait_for,
                                                                            rig_model):
    plant, ctl, op = _graph(ros_context, spin_nodes)
    assert _state(op, wait_for) == "unconfigured" and ctl.controller is None
    _more_samples(plant, wait_for, 500, "samples while unconfigured")
    assert _zero(op.commands) and plant.missed == 0              # every sample answered, with 0 V

    assert not _transition(op, wait_for, "activate")            # not from unconfigured
    assert _state(op, wait_for) == "unconfigured"
    assert _transition(op, wait_for, "configure")
    assert _state(op, wait_for) == "inactive" and ctl.controller is not None
    ctl.controller.set_model(rig_model.model, rig_model.inter_sample)
    ctl.controller.prepare_speed(1000.0)
    seen = len(op.commands)
    _more_samples(plant, wait_for, 500, "samples while inactive")
    assert _zero(op.commands[seen:]) and plant.missed == 0

    assert _transition(op, wait_for, "activate")
    assert _state(op, wait_for) == "active"
    active_from = len(op.commands)
    _more_samples(plant, wait_for, 6000, "6 s of tracking")
    status = ctl.controller.status()
    assert status.mode is Mode.TRACKING and status.reference_revision == 1 and status.index_seen
    assert status.rms_tracking_error_um < 1.5          # of a 12 um peak-to-peak run-out reference
    assert max(abs(c.voltage_d_v) for c in op.commands[active_from:]) > 5.0     # it commands

    assert _transition(op, wait_for, "deactivate")
    assert _state(op, wait_for) == "inactive"
    off = len(op.commands)
    _more_samples(plant, wait_for, 300, "samples after deactivate")
    assert _zero(op.commands[off + 2:])                 # at most 150 V: 0 V within two 100 V slew steps
    assert _transition(op, wait_for, "cleanup")
    assert _state(op, wait_for) == "unconfigured" and ctl.controller is None
    seen = len(op.commands)
    _more_samples(plant, wait_for, 200, "samples after cleanup")
    assert _zero(op.commands[seen:]) and plant.missed == 0
    _assert_rated_and_slew_limited(op.commands)


def test_a_latched_fault_is_cleared_by_deactivate_and_activate(ros_context, spin_nodes, wait_for, rig_model):
    dropout = {"from": None}

    def fault(s):
        if dropout["from"] is not None and dropout["from"] <= s.sample_index < dropout["from"] + 20:
            s.eddy_b_um = math.nan
        return s
    plant, ctl, op = _graph(ros_context, spin_nodes, fault, rearm_after_samples=0)
    assert _transition(op, wait_for, "configure")
    ctl.controller.set_model(rig_model.model, rig_model.inter_sample)
    ctl.controller.prepare_speed(1000.0)
    assert _transition(op, wait_for, "activate")
    _more_samples(plant, wait_for, 2000, "tracking before the dropout")
    assert ctl.controller.mode is Mode.TRACKING
    dropout["from"] = plant.samples_published + 50
    wait_for(lambda: ctl.controller.mode is Mode.FAULT, timeout_s=30, what="the dropout's fault")
    assert "invalid samples" in ctl.controller.status().fault_reason
    _more_samples(plant, wait_for, 1000, "good samples after the dropout")
    assert ctl.controller.mode is Mode.FAULT            # latched: good samples do not re-arm it
    latched = len(op.commands)
    _more_samples(plant, wait_for, 100, "more samples in the fault")
    assert _zero(op.commands[latched:])

    assert _transition(op, wait_for, "deactivate") and _transition(op, wait_for, "activate")
    assert _state(op, wait_for) == "active"
    _more_samples(plant, wait_for, 4000, "tracking after the re-activation")
    status = ctl.controller.status()
    assert status.mode is Mode.TRACKING and status.index_seen and status.reference_revision == 1
    assert status.rms_tracking_error_um < 1.5
    assert "invalid samples" in status.last_fault_reason
    _assert_rated_and_slew_limited(op.commands)


def test_autostart_is_read_only_and_a_bad_parameter_still_stops_the_start(ros_context):
    with pytest.raises(ValueError, match="watchdog_clock"):
        LqgControllerNode(context=ros_context, parameter_overrides=[Parameter("watchdog_clock", value="sometimes")])
    ctl = LqgControllerNode(context=ros_context)
    try:
        assert ctl.controller is not None and ctl._state_machine.current_state[1] == "active"
        result = ctl.set_parameters([Parameter("autostart", value=False)])[0]
        assert not result.successful and "read-only" in result.reason
    finally:
        ctl.destroy_node()


def test_the_watchdog_takes_the_samples_that_queued_while_the_process_stalled(ros_context, wait_for):
    # A stalled process wakes with samples waiting and its watchdog timer due; whichever the executor runs
    # first, the samples that arrived are handled before the gap is judged (the stream did not stop).
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=[Parameter("watchdog_clock", value="wall")])
    feeder = Node("stalled_feeder", context=ros_context)
    pub = feeder.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
    try:
        wait_for(lambda: ctl.count_publishers(contract.SPINDLE_SAMPLE) == 1, what="sample publisher discovered")
        for n in range(5):
            pub.publish(SpindleSample(sample_index=n, period_s=1e-3, spindle_speed_rpm=3000.0))
        time.sleep(0.3)                      # delivered, not dispatched (nothing spins the controller)
        assert ctl._last_sample_s is None
        ctl._on_watchdog()
        assert ctl._last_sample_s is not None and ctl.caught_up == 4     # all five taken, the newest answered
    finally:
        feeder.destroy_node()
        ctl.destroy_node()
