"""spindle_plant as a managed node (the driver), over its real lifecycle services (in-process, real DDS).

With autostart false it starts unconfigured (no machine, no samples); configured it is inactive: samples flow and
the actuators get 0 V whatever the commands; activate applies them; deactivate ramps to 0 V through the slew limit
(100 V per period at 1e5 V/s, 1 kHz).  What the plant integrates is observed by wrapping ``plant.machine.step``.
"""
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode

pytestmark = pytest.mark.graph

STATUS = "spindle_plant: driver"


class Operator(Node):
    """Answers every sample with +-``volts`` (B = -V, D = +V); the lifecycle client; keeps the plant's diagnostics."""

    def __init__(self, context, volts: float):
        super().__init__("plant_operator", context=context)
        self.volts = volts
        self.diagnostics = []
        self.pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._answer, contract.CONTROL_STREAM)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diagnostics, 10)
        self.get_state = self.create_client(GetState, "/spindle_plant/get_state")
        self.change_state = self.create_client(ChangeState, "/spindle_plant/change_state")

    def _answer(self, s):
        self.pub.publish(ActuatorCommand(sample_index=s.sample_index, voltage_b_v=-self.volts,
                                         voltage_d_v=self.volts, commander=self.get_fully_qualified_name()))

    def _on_diagnostics(self, msg):
        self.diagnostics += [st for st in msg.status if st.name == STATUS]


def _call(wait_for, client, request):
    wait_for(client.service_is_ready, what=client.srv_name)
    future = client.call_async(request)
    wait_for(future.done, timeout_s=10, what=f"answer of {client.srv_name}")
    return future.result()


def _state(op, wait_for) -> str:
    return _call(wait_for, op.get_state, GetState.Request()).current_state.label


def _transition(op, wait_for, label: str) -> bool:
    return _call(wait_for, op.change_state, ChangeState.Request(transition=Transition(label=label))).success


def _observe(plant) -> list:
    """(V_B, V_D) of every period the plant integrates from now on."""
    applied, step = [], plant.machine.step

    def observed(vb, vd, *args, **kwargs):
        applied.append((vb, vd))
        return step(vb, vd, *args, **kwargs)
    plant.machine.step = observed
    return applied


def _more(applied, wait_for, n: int, what: str):
    start = len(applied)
    wait_for(lambda: len(applied) >= start + n, timeout_s=60, what=what)


def _reported(op, wait_for, state: str):
    def seen():
        return next((st for st in reversed(op.diagnostics)
                     if {kv.key: kv.value for kv in st.values}.get("lifecycle_state") == state), None)
    wait_for(lambda: seen() is not None, timeout_s=10, what=f"a '{state}' diagnostic")
    return seen()


def _graph(ros_context, spin_nodes, volts, **params):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in ({"autostart": False, "surface_revs": 0, "rpm": 1000.0,
                                            "lockstep_timeout_s": 1.0} | params).items()])
    op = Operator(ros_context, volts)
    spin_nodes(plant, op)
    return plant, op


def test_inactive_applies_0_v_active_applies_the_commands_and_deactivate_ramps_to_0_v(ros_context, spin_nodes,
                                                                                       wait_for):
    plant, op = _graph(ros_context, spin_nodes, 30.0)
    assert _state(op, wait_for) == "unconfigured" and plant.machine is None
    status = _reported(op, wait_for, "unconfigured")
    assert status.level == status.OK and status.hardware_id == "simulated-spindle"
    assert plant.samples_published == 0
    assert not _transition(op, wait_for, "activate")           # not from unconfigured

    assert _transition(op, wait_for, "configure")
    assert _state(op, wait_for) == "inactive"
    applied = _observe(plant)
    _more(applied, wait_for, 300, "periods while inactive")
    assert all(v == (0.0, 0.0) for v in applied)               # 30 V commanded, 0 V applied
    assert plant.ignored_commands >= 300 and plant.missed == 0  # each answer still closed its period
    status = _reported(op, wait_for, "inactive")
    assert status.level == status.OK and status.message.startswith("inactive")

    assert _transition(op, wait_for, "activate")
    assert _state(op, wait_for) == "active"
    on = len(applied)
    _more(applied, wait_for, 300, "periods while active")
    assert applied[-1] == (-30.0, 30.0)
    assert sum(v == (-30.0, 30.0) for v in applied[on:]) >= 290

    op.volts = 150.0
    wait_for(lambda: applied[-1] == (-150.0, 150.0), timeout_s=10, what="150 V applied")
    assert _transition(op, wait_for, "deactivate")
    off = max(i for i, v in enumerate(applied) if v == (-150.0, 150.0)) + 1
    _more(applied, wait_for, 200, "periods after deactivate")
    assert applied[off:off + 2] == [(-50.0, 50.0), (0.0, 0.0)]    # 150 -> 50 -> 0 V: the slew limit
    assert all(v == (0.0, 0.0) for v in applied[off + 1:])

    assert _transition(op, wait_for, "activate")               # re-armed: the commands apply again
    wait_for(lambda: applied[-1] == (-150.0, 150.0), timeout_s=10, what="150 V applied after re-activation")
    assert _transition(op, wait_for, "deactivate") and _transition(op, wait_for, "cleanup")
    assert _state(op, wait_for) == "unconfigured" and plant.machine is None


def test_inactive_in_real_time_keeps_publishing_samples_at_0_v(ros_context, spin_nodes, wait_for):
    plant, op = _graph(ros_context, spin_nodes, 20.0, mode="realtime")
    assert _transition(op, wait_for, "configure")
    applied = _observe(plant)
    _more(applied, wait_for, 300, "real-time periods while inactive")
    assert all(v == (0.0, 0.0) for v in applied) and plant.ignored_commands > 0
    assert _transition(op, wait_for, "activate")
    wait_for(lambda: applied[-1] == (-20.0, 20.0), timeout_s=10, what="20 V applied when active")


def test_a_bad_parameter_is_refused_at_configure_and_autostart_is_read_only(ros_context, spin_nodes, wait_for):
    with pytest.raises(ValueError, match="lockstep_max_speed"):
        SpindlePlantNode(context=ros_context, parameter_overrides=[Parameter("lockstep_max_speed", value=-1.0)])
    plant, op = _graph(ros_context, spin_nodes, 0.0, lockstep_max_speed=-1.0)
    assert not _transition(op, wait_for, "configure")
    assert _state(op, wait_for) == "unconfigured" and plant.machine is None
    result = plant.set_parameters([Parameter("autostart", value=True)])[0]
    assert not result.successful and "read-only" in result.reason
