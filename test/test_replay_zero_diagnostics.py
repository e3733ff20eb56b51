"""replay and zero_controller on /diagnostics: "<node>: <task>", hardware_id, their loop rates."""
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import SpindleSample
from planer_tools import contract
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.replay import write_log
from plant_sim.replay_node import ReplayNode
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode
import pytest

pytestmark = pytest.mark.graph


class Listener(Node):
    def __init__(self, context):
        super().__init__("diag_listener", context=context)
        self.statuses = []
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, lambda m: self.statuses.extend(m.status), 50)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, lambda m: None, contract.CONTROL_STREAM)

    def latest(self, name):
        found = [s for s in self.statuses if s.name == name]
        return found[-1] if found else None


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def _replay(ctx, tmp_path, samples=4000):
    machine = SimulatedSpindle(SpindleConfig(), seed=3)
    log = tmp_path / "log.csv"
    write_log(log, [machine.last_reading] + [machine.step(0.0, 0.0) for _ in range(samples - 1)])
    return ReplayNode(context=ctx, parameter_overrides=[Parameter("log_path", value=str(log)),
                                                        Parameter("wait_for_subscribers", value=1)])


def test_replay_reports_its_playback_rate_against_the_logs(ros_context, spin_nodes, wait_for, tmp_path):
    replay, listen = _replay(ros_context, tmp_path), Listener(ros_context)
    spin_nodes(replay, listen)
    wait_for(lambda: listen.latest("replay: playback") is not None
             and _values(listen.latest("replay: playback"))["state"] == "playing", timeout_s=20, what="playback")
    st = listen.latest("replay: playback")
    v = _values(st)
    assert st.hardware_id == "replay-log" and float(v["expected_rate_hz"]) == 1000.0
    assert float(v["sample_rate_hz"]) > 0 and v["rate_checked"] == "true"


def test_replay_warns_when_playback_falls_behind_the_log(ros_context, tmp_path):
    replay = _replay(ros_context, tmp_path)
    try:
        now = time.monotonic()
        replay._t_wall0, replay._window, replay.published = now - 1.0, (now - 1.0, 0), 500   # half the rate
        level, message, values = replay._judge(False)
        assert level == 1 and "expected 1000 Hz" in message                       # WARN
        replay.published = 1000
        assert replay._judge(False)[0] == 0
    finally:
        replay.destroy_node()


def test_zero_controller_reports_what_it_answers(ros_context, spin_nodes, wait_for):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[Parameter("surface_revs", value=0),
                                                                      Parameter("max_samples", value=3000)])
    zero, listen = ZeroControllerNode(context=ros_context), Listener(ros_context)
    spin_nodes(plant, zero, listen)
    wait_for(lambda: listen.latest("zero_controller: answers") is not None
             and float(_values(listen.latest("zero_controller: answers"))["answer_rate_hz"]) > 0,
             timeout_s=30, what="zero_controller's status")
    st = listen.latest("zero_controller: answers")
    assert st.hardware_id and st.level == b"\x00" and int(_values(st)["answered"]) > 0
