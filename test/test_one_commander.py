"""Exactly one commander: a rogue controller on the same domain never moves the actuators.

The graph of `spindle_plant`, `runout_reference` and an identified `lqg_controller` tracks; then a
`zero_controller` is started in its own process, as an operator could by mistake in another terminal.
"""
import math
import signal
import statistics
import subprocess
import time

from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from planer_msgs.msg import ActuatorCommand, ControllerStatus, SpindleSample, SurfaceQuality
from planer_tools import contract
from plant_sim.commander import CommanderLock
from plant_sim.spindle_plant_node import SpindlePlantNode
from rclpy.parameter import Parameter
from spindle_control.controller_io import Mode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode
import pytest

pytestmark = pytest.mark.graph


class Recorder(Node):
    def __init__(self, context):
        super().__init__("commander_recorder", context=context)
        self.applied = {}            # sample_index -> (B, D) applied over the period the sample closes
        self.commands = {}           # commander -> {sample_index: (B, D)}
        self.first_rogue_s = None
        self.errors = []             # (wall time, message) of ERROR diagnostics from the plant
        self.qualities, self.statuses = [], []
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample,
                                 contract.with_depth(contract.CONTROL_STREAM, 1000))
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self._on_command,
                                 contract.with_depth(contract.CONTROL_STREAM, 1000))
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diagnostics, 10)
        self.create_subscription(SurfaceQuality, contract.GROUND_TRUTH_QUALITY, self.qualities.append,
                                 contract.RESULTS)
        self.create_subscription(ControllerStatus, contract.CONTROLLER_STATUS, self.statuses.append, contract.RESULTS)

    def _on_sample(self, s):
        self.applied[s.sample_index] = (s.applied_voltage_b_v, s.applied_voltage_d_v)

    def _on_command(self, c):
        self.commands.setdefault(c.commander, {})[c.sample_index] = (c.voltage_b_v, c.voltage_d_v)
        if c.commander == "/zero_controller" and self.first_rogue_s is None:
            self.first_rogue_s = time.monotonic()

    def _on_diagnostics(self, msg):
        for st in msg.status:
            if st.name == "spindle_plant: driver" and st.level == DiagnosticStatus.ERROR:
                self.errors.append((time.monotonic(), st.message))


def _sd_after(qualities, sample_after: int, plant_period_s: float):
    return [q.width_sd_mm for q in qualities
            if q.header.stamp.sec + 1e-9 * q.header.stamp.nanosec > sample_after * plant_period_s]


@pytest.mark.realtime
def test_a_rogue_controller_is_never_obeyed_reported_and_the_cut_unchanged(ros_context, spin_nodes, wait_for,
                                                                             ros_env, identify_call):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("rpm", value=1000.0), Parameter("feed_speed_mm_s", value=133.3)])
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=[Parameter("rpm", value=1000.0)])
    ref = RunoutReferenceNode(context=ros_context)
    rec = Recorder(ros_context)
    spin_nodes(plant, ctl, ref, rec)
    call = identify_call(rec)
    wait_for(call.ready, what="Identify action")
    call.send()
    wait_for(call.done, timeout_s=120, what="identification")
    assert call.result().success, call.result().message
    settled = plant.samples_published + 3000
    wait_for(lambda: plant.samples_published > settled + 3000, timeout_s=120, what="6 s of tracking")
    before = _sd_after(rec.qualities, settled, 1e-3)
    rogue_from = plant.samples_published
    rogue = subprocess.Popen(["zero_controller"], env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
    try:
        wait_for(lambda: rec.first_rogue_s is not None, timeout_s=30, what="the rogue's first command")
        wait_for(lambda: rec.errors, timeout_s=3, what="ERROR on /diagnostics")
        assert rec.errors[0][0] - rec.first_rogue_s < 1.0
        assert "/zero_controller" in rec.errors[0][1] and "obeying /lqg_controller" in rec.errors[0][1]
        start = plant.samples_published
        wait_for(lambda: plant.samples_published > start + 3000, timeout_s=120, what="3 s with the rogue")
        wait_for(lambda: rec.statuses and "/zero_controller" in rec.statuses[-1].rival_commanders,
                 what="the controller reporting the rival")
        rivals, status = list(ctl.rivals), ctl.controller.status()
    finally:
        rogue.send_signal(signal.SIGTERM)
        rogue.communicate(timeout=10)
    during = _sd_after(rec.qualities, start, 1e-3)
    # none of the rogue's commands was applied: each sample's applied voltages are the controller's answer
    # to the sample before (lock-step), also while the rogue answered every sample first; where the plant
    # timed out waiting for that answer (a miss, counted) it held the previous voltages
    ours, theirs = rec.commands["/lqg_controller"], rec.commands["/zero_controller"]
    assert len(theirs) > 1000
    checked = [k for k in range(rogue_from, start + 3000) if k in rec.applied and k - 1 in rec.applied]
    assert len(checked) > 3000
    mismatched = [k for k in checked if rec.applied[k] != ours.get(k - 1)]
    held = [k for k in mismatched if rec.applied[k] == rec.applied[k - 1]]
    assert mismatched == held, f"samples applied something else: {sorted(set(mismatched) - set(held))[:3]}"
    assert len(held) <= plant.missed
    assert any(abs(v) > 1.0 for k in checked for v in rec.applied[k])      # the controller was really working
    # (a rogue command the plant's keep-last queue dropped under load was not applied either)
    assert plant.lock.locked == "/lqg_controller" and plant.lock.refused["/zero_controller"] >= 0.95 * len(theirs)
    assert status.mode is Mode.TRACKING and rivals == ["/zero_controller"]
    assert rec.statuses[-1].driver_commander == "/lqg_controller"
    assert ctl.driver_commander == "/lqg_controller"
    # the cut: eq. 8.2 width SD per ground-truth block, before against during the rogue
    assert len(before) >= 5 and len(during) >= 5
    spread = max(statistics.pstdev(before), 1e-4)
    assert abs(statistics.mean(during) - statistics.mean(before)) < 4 * spread + 1e-3, (before, during)
    assert all(math.isfinite(v) for v in during)


def test_the_lock_refuses_others_and_hands_over_only_when_the_commander_left():
    lock = CommanderLock()
    pubs = {"/lqg_controller", "/zero_controller"}
    assert lock.check("/lqg_controller", pubs).apply and lock.locked == "/lqg_controller"
    verdict = lock.check("/zero_controller", pubs)
    assert not verdict.apply and "obeys /lqg_controller" in verdict.reason
    assert not lock.check("", pubs).apply                       # unnamed
    assert not lock.check("/ghost", pubs).apply                 # not on the graph
    assert lock.refused == {"/zero_controller": 1, "<unnamed>": 1, "/ghost": 1} and lock.refused_total == 3
    assert lock.release_if_gone(pubs) == "" and lock.locked == "/lqg_controller"
    assert lock.release_if_gone({"/zero_controller"}) == "/lqg_controller" and lock.handovers == 1
    assert lock.check("/zero_controller", {"/zero_controller"}).apply and lock.locked == "/zero_controller"


def test_a_sender_whose_node_is_not_discovered_yet_is_not_refused_for_its_name():
    """Across hosts the graph knows a publisher before the node owning it: the first command still counts."""
    lock = CommanderLock()
    assert not lock.check("/lqg_controller", set()).apply
    assert lock.check("/lqg_controller", set(), undiscovered=1).apply and lock.locked == "/lqg_controller"
    assert lock.release_if_gone(set(), undiscovered=1) == ""


def test_a_configured_commander_is_the_only_one_obeyed():
    lock = CommanderLock("lqg_controller")
    pubs = {"/lqg_controller", "/zero_controller"}
    assert not lock.check("/zero_controller", pubs).apply and lock.locked == ""
    assert lock.check("/lqg_controller", pubs).apply


@pytest.mark.unit
def test_a_relative_configured_commander_is_in_the_drivers_namespace():
    lock = CommanderLock("lqg_controller", namespace="/top")
    pubs = {"/top/lqg_controller", "/lqg_controller"}
    assert lock.configured == "/top/lqg_controller"
    assert not lock.check("/lqg_controller", pubs).apply and lock.check("/top/lqg_controller", pubs).apply
    assert CommanderLock("/bottom/lqg_controller", namespace="/top").configured == "/bottom/lqg_controller"
