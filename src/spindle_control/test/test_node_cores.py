"""The controller node's ROS-free parts: plant clock, 0 V ramp, reference sources, live changes, report."""
import math

import pytest

from planer_tools import diagnostics as diag
from spindle_control.controller import ControllerConfig, ControllerConfigError, Mode, SpindleController
from spindle_control.controller_report import ControllerReport, NodeView
from spindle_control.live_change import LiveChangeQueue
from spindle_control.output_limit import ramp_to_zero
from spindle_control.plant_clock import PLANT_MODE_WAIT_S, PlantClock
from spindle_control.reference_sources import GRAPH_WAIT_S, WAIT, ReferenceSources

pytestmark = pytest.mark.unit

PLANT = ("/", "spindle_plant")


def test_the_plant_clock_turns_the_wall_watchdog_off_only_for_lockstep_publishers():
    clock = PlantClock("plant")
    assert clock.wall_watchdog and clock.follows_plant          # nobody publishes yet: real time
    assert clock.publishers({PLANT}, 10.0) == set()
    assert not clock.wall_watchdog and clock.unanswered() == [PLANT]   # waiting for its answer
    assert clock.update(10.0 + PLANT_MODE_WAIT_S + 0.01)               # no answer in time: real time
    clock.answered(PLANT, "lockstep", 12.0)
    assert not clock.wall_watchdog and clock.unanswered() == []
    other = ("/", "bare_driver")
    clock.publishers({PLANT, other}, 13.0)
    clock.answered(other, "", 13.1)                                     # no 'mode' parameter
    assert clock.modes == {PLANT: "lockstep", other: "unknown"} and clock.wall_watchdog
    assert clock.publishers({PLANT}, 14.0) == {other} and not clock.wall_watchdog
    clock.answered(other, "lockstep", 14.1)                            # gone meanwhile: ignored
    assert other not in clock.modes


@pytest.mark.parametrize("setting, on", [("wall", True), ("none", False)])
def test_wall_and_none_ignore_what_the_plant_says(setting, on):
    clock = PlantClock(setting)
    clock.publishers({PLANT}, 0.0)
    clock.answered(PLANT, "lockstep", 0.0)
    assert clock.wall_watchdog is on and not clock.follows_plant


def test_an_unknown_watchdog_clock_is_refused_naming_the_parameter():
    with pytest.raises(ValueError, match=r"parameter watchdog_clock = 'off': expected one of 'plant', 'wall', 'none'"):
        PlantClock("off")


def test_the_zero_ramp_follows_the_slew_limit_and_its_horizon_carries_the_rest():
    u, horizon = ramp_to_zero(25.0, 10.0, 4)
    assert u == 15.0 and horizon == [5.0, 0.0, 0.0, 0.0]
    u, horizon = ramp_to_zero(-3.0, 10.0, 2)
    assert u == 0.0 and horizon == [0.0, 0.0]
    assert ramp_to_zero(-25.0, 10.0, 0) == (-15.0, [])
    assert ramp_to_zero(math.nan, 10.0, 1) == (0.0, [0.0])
    with pytest.raises(ValueError, match="step_v = 0.0"):
        ramp_to_zero(1.0, 0.0, 1)


def test_reference_sources_wait_for_the_graph_then_refuse_with_the_reason():
    src = ReferenceSources(["runout_reference"], "/planer/runout_reference")
    graph = {"/runout_reference"}
    assert src.problem("/runout_reference", graph, 0.0) is None
    assert src.problem("/elsewhere/runout_reference", set(), GRAPH_WAIT_S / 2) == WAIT
    assert src.problem("/elsewhere/runout_reference", set(), GRAPH_WAIT_S) == (
        "from /elsewhere/runout_reference, which does not publish on /planer/runout_reference (name not on the graph)")
    assert src.problem("/rogue", graph, 0.0) == "from /rogue, not an allowed publisher (runout_reference)"
    assert src.problem("", graph, 0.0) == "names no publisher"
    assert [src.count_refusal("/rogue"), src.count_refusal(""), src.count_refusal("/rogue")] == [1, 1, 2]
    assert src.refused == {"/rogue": 2, "<unnamed>": 1}


def test_live_changes_wait_for_the_next_sample_and_the_newest_limits_win():
    ctl = SpindleController(ControllerConfig())
    queue = LiveChangeQueue(ctl)
    queue.submit(voltage_limit_v=100.0)
    queue.submit(slew_limit_v_per_s=5e4)
    assert ctl.config.voltage_limit_v == 150.0 and queue.pending     # nothing touched before the sample
    assert queue.apply_pending() == 1                                 # one change: both values merged
    assert ctl.config.voltage_limit_v == 100.0 and ctl.config.slew_limit_v_per_s == 5e4
    assert ctl.limiter.limit_v == 100.0 and queue.apply_pending() == 0
    queue.submit(learning_gain=0.5)
    queue.join()
    assert queue.apply_pending() == 1 and ctl.config.learning_gain == 0.5
    with pytest.raises(ControllerConfigError, match="voltage_limit_v = 200.0"):
        queue.submit(voltage_limit_v=200.0)
    with pytest.raises(ControllerConfigError, match="alpha"):
        queue.submit(alpha=2.0)
    assert not queue.pending


def _view(**k):
    base = dict(commands=1000, caught_up=0, since_sample_s=0.001, rate_checked=True, expected_rate_hz=1000.0)
    return NodeView(**{**base, **k})


def test_the_report_judges_each_window_and_names_the_node_s_problems_first():
    ctl = SpindleController(ControllerConfig())
    report = ControllerReport()
    level, message, values = report.judge(ctl.status(), _view(commands=0), advance=True)
    level, message, values = report.judge(ctl.status(), _view(commands=1000), advance=False)
    assert values["samples_in_window"] == 1000 and values["identification"] == "none"
    assert values["applied_reports"] == "followed" and values["driver_commander"] == "none"
    level, message, _ = report.judge(ctl.status(), _view(problems=("driver reports stale", None),
                                                         applied_followed=False))
    assert level == diag.ERROR and message.startswith("driver reports stale; ")
    level, message, values = report.inactive("inactive", 12.5, _view(driver_commander="/lqg_controller"))
    assert level == diag.OK and values["last_voltage_v"] == 12.5 and "0 V" in message


def test_a_fault_is_news_once_until_it_is_left_or_re_armed():
    report = ControllerReport()
    assert [report.fault_news(m) for m in (Mode.FAULT, Mode.FAULT, Mode.TRACKING, Mode.FAULT)] == \
        [True, False, False, True]
    report.rearm()
    assert report.fault_news(Mode.FAULT)
