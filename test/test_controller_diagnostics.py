"""lqg_controller on /diagnostics: the level rules (plain functions) and, over real DDS, a dead probe at
ERROR with its reason within 1 s."""
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import SpindleSample
from planer_tools import contract
from planer_tools import diagnostics as diag
from spindle_control.lqg_controller_node import LqgControllerNode
import pytest

pytestmark = pytest.mark.graph

NAME = "lqg_controller: control"


# --- the rules, no ROS ---
def _w(**kw):
    base = dict(mode="tracking", window_s=1.0, samples=1000, since_sample_s=0.001, expected_rate_hz=1000.0)
    return diag.ControllerWindow(**{**base, **kw})


def test_a_healthy_loop_is_ok():
    level, message = diag.controller_level(_w())
    assert level == diag.OK and message.startswith("tracking")


def test_a_fault_is_error_with_its_reason_even_without_samples():
    level, message = diag.controller_level(_w(mode="fault", fault_reason="5 consecutive invalid samples"))
    assert level == diag.ERROR and "5 consecutive invalid samples" in message
    level, message = diag.controller_level(_w(mode="fault", fault_reason="watchdog", since_sample_s=3.0, samples=0))
    assert level == diag.ERROR and "watchdog" in message and "no sample for 3.0 s" in message


def test_no_sample_in_the_last_second_is_stale():
    assert diag.controller_level(_w(since_sample_s=None, samples=0, mode="idle")) == (diag.STALE,
                                                                                      "idle: no sample yet")
    level, message = diag.controller_level(_w(since_sample_s=1.5, samples=0))
    assert level == diag.STALE and "1.5 s" in message
    assert diag.controller_level(_w(since_sample_s=0.9))[0] == diag.OK


def test_saturation_dropouts_rivals_and_rate_warn():
    assert diag.controller_level(_w(saturations=3))[0] == diag.WARN
    assert "saturating" in diag.controller_level(_w(saturations=3))[1]
    assert diag.controller_level(_w(dropouts=2))[0] == diag.WARN
    assert "/other" in diag.controller_level(_w(rivals=("/other",)))[1]
    level, message = diag.controller_level(_w(samples=700))
    assert level == diag.WARN and "700 Hz, expected 1000 Hz" in message
    assert diag.controller_level(_w(samples=950))[0] == diag.OK          # within 10 %
    assert diag.controller_level(_w(samples=50, rate_checked=False))[0] == diag.OK   # lock-step sets the pace


def test_level_words_names_and_key_values():
    assert [diag.level_word(v) for v in (0, 1, 2, 3, 7)] == ["OK", "WARN", "ERROR", "STALE", "LEVEL7"]
    assert diag.level_word(DiagnosticStatus.ERROR) == "ERROR"     # the message's byte constant
    assert diag.status_name("/machine/lqg_controller", "control") == NAME
    assert diag.worst(diag.OK, diag.ERROR, diag.WARN) == diag.ERROR
    assert diag.key_values({"a": 1.5, "b": True, "c": (), "d": ("x", "y")}) == [
        ("a", "1.5"), ("b", "true"), ("c", "none"), ("d", "x, y")]


# --- over DDS ---
class DiagProbe(Node):
    """Publishes samples; records (arrival time, status) of lqg_controller's diagnostics."""

    def __init__(self, context):
        super().__init__("diag_probe", context=context)
        self.seen = []
        self.sample_pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diag, 10)

    def _on_diag(self, msg):
        now = time.monotonic()
        self.seen += [(now, s) for s in msg.status if s.name == NAME]

    def after(self, t):
        return [s for when, s in self.seen if when > t]


def _sample(k, a=0.0, b=0.0):
    return SpindleSample(sample_index=k, period_s=1e-3, encoder_count=(k * 33) % 2000, index_seen=True,
                         angle_rad=0.0, eddy_a_um=a, eddy_b_um=b, spindle_speed_rpm=1000.0)


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def test_a_dead_probe_is_error_with_the_reason_within_1_s(ros_context, spin_nodes, wait_for):
    from planer_bringup.scenarios import appendix_b_model
    # no wall-clock watchdog: a pause of this Python publisher must not be the fault under test
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=[Parameter("watchdog_clock", value="none")])
    ctl.controller.set_model(appendix_b_model())
    probe = DiagProbe(ros_context)
    spin_nodes(ctl, probe)
    wait_for(lambda: probe.seen, what="a diagnostic from lqg_controller")
    first = probe.seen[0][1]
    assert first.level == DiagnosticStatus.STALE and "no sample yet" in first.message
    assert first.hardware_id
    wait_for(lambda: probe.sample_pub.get_subscription_count() > 0, what="controller subscription")
    k = 0
    healthy_from = time.monotonic()
    while not [s for s in probe.after(healthy_from + 0.05) if _values(s)["samples_in_window"] != "0"]:
        probe.sample_pub.publish(_sample(k))
        k += 1
        time.sleep(1e-3)
        assert time.monotonic() - healthy_from < 5.0, "no diagnostic while samples flow"
    healthy = probe.after(healthy_from + 0.05)[-1]
    assert healthy.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN), healthy.message
    values = _values(healthy)
    assert values["mode"] == "tracking" and int(values["samples_processed"]) > 0
    for key in ("sample_rate_hz", "expected_rate_hz", "saturation_count", "fault_reason", "identification",
                "dropouts", "watchdog_trips"):
        assert key in values
    assert values["expected_rate_hz"] == "1000"

    dead = time.monotonic()
    for j in range(10):                          # probe B reads NaN: a run of invalid samples
        probe.sample_pub.publish(_sample(k + j, b=math.nan))
        time.sleep(1e-3)
    errors = lambda: [(w, s) for w, s in probe.seen if w > dead and s.level == DiagnosticStatus.ERROR]  # noqa: E731
    wait_for(errors, timeout_s=2.0, what="an ERROR diagnostic after the dead probe")
    when, error = errors()[0]
    assert when - dead < 1.0
    # the fault is reported at once: before it, at most the 1 Hz report that raced the NaN samples
    assert len([w for w, _ in probe.seen if dead < w < when]) <= 1
    assert "consecutive invalid samples" in error.message
    values = _values(error)
    assert values["mode"] == "fault" and "invalid samples" in values["fault_reason"]
    assert int(values["dropouts"]) >= 5
