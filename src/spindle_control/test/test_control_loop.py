"""ControlLoop (the controller node's work around each sample, no ROS): arming, catch-up, 0 V ramp, events."""
import math

import numpy as np
import pytest

from planer_tools import thesis_reference
from spindle_control.applied_reports import FRESH
from spindle_control.control_loop import ControlLoop, Incoming
from spindle_control.controller import ControllerConfig, Mode, Sample, SpindleController
from spindle_control.identification_job import IdentificationJob
from spindle_control.plant_clock import PlantClock
from spindle_control.plant_model import StateSpaceModel

pytestmark = pytest.mark.unit

NAME = "/lqg_controller"


def tracking_controller(**cfg):
    t = thesis_reference.table("appendix_b_model")
    model = StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")
    return SpindleController(ControllerConfig(**cfg), model)


def make_loop(clock="none", **cfg):
    events, job = [], IdentificationJob(store=lambda entry: None)
    loop = ControlLoop(NAME, job, events.append)
    loop.configure(tracking_controller(**cfg), PlantClock(clock))
    return loop, events


def sample(k, applied_u_v=0.0, command=None, commander=NAME):
    return Incoming(Sample(k, (k * 33) % 2000, True, 1.0, 1.0, 1000.0, None, applied_u_v),
                    k - 1 if command is None else command, FRESH, commander)


def test_not_armed_the_last_voltage_ramps_to_zero_through_the_slew_limit():
    loop, events = make_loop()
    loop.idle_u_v = 25.0
    cmd = loop.handle([sample(0), sample(1)], 10.0, 3)
    assert (cmd.sample_index, cmd.voltage_d_v, cmd.voltage_b_v) == (1, 15.0, -15.0)
    assert list(cmd.horizon_u_v) == [5.0, 0.0, 0.0] and cmd.speed_rpm == 1000.0
    assert loop.commands == 1 and loop.caught_up == 1 and loop.controller.status().samples_processed == 0
    assert loop.last_sample_s is not None and events == []


def test_armed_a_batch_updates_the_estimator_with_each_and_answers_only_the_newest():
    loop, events = make_loop()
    loop.arm()
    for k in range(5):
        loop.handle([sample(k)], 10.0, 0)
    cmd = loop.handle([sample(5), sample(6), sample(7)], 10.0, 0)
    assert cmd.sample_index == 7 and loop.commands == 6 and loop.caught_up == 2
    assert loop.controller.status().samples_processed == 8 and loop.controller.mode is Mode.TRACKING
    assert cmd.horizon_u_v is not None and cmd.horizon_u_v.size == ControllerConfig().horizon_samples


def test_a_sample_naming_another_commander_holds_a_fault_reported_once():
    loop, events = make_loop()
    loop.arm()
    loop.handle([sample(0)], 10.0, 0)
    for k in (1, 2, 3):
        cmd = loop.handle([sample(k, commander="/rogue")], 10.0, 0)
    assert loop.controller.mode is Mode.FAULT and (cmd.voltage_b_v, cmd.voltage_d_v) == (0.0, 0.0)
    assert "the driver obeys /rogue" in loop.controller.status().fault_reason
    assert events == ["fault"] and loop.driver_commander == "/rogue"


def test_applied_reports_that_do_not_follow_are_noticed_and_no_longer_taken():
    loop, events = make_loop()
    loop.arm()
    for k in range(40):                        # a driver reporting 'fresh, command 0, 0 V' forever
        loop.handle([sample(k, applied_u_v=0.0, command=0)], 10.0, 0)
    assert not loop.applied.trusted and events == ["applied"]
    assert "applied_source fresh" in loop.applied.report


def test_disarm_refuses_a_waiting_identification_and_arm_restarts_from_a_held_fault():
    loop, events = make_loop()
    loop.arm()
    loop.handle([sample(0)], 10.0, 0)
    outcomes = []
    loop.job.request(outcomes.append, lambda *f: None, None)
    loop.idle_u_v, last_v = 99.0, loop.controller.status().last_voltage_v
    loop.disarm("inactive (lifecycle deactivate)")
    assert not loop.armed and loop.idle_u_v == last_v      # the 0 V ramp starts where the loop stopped
    assert outcomes[0].message == "identification refused: lqg_controller inactive (lifecycle deactivate)"
    assert loop.controller.mode is Mode.FAULT
    loop.arm()
    assert loop.armed and loop.controller.mode is Mode.TRACKING


def test_the_watchdog_runs_only_with_the_wall_clock_and_trips_on_a_gap():
    quiet, _ = make_loop("none", horizon_samples=0)
    quiet.arm()
    quiet.handle([sample(0)], 10.0, 0)
    assert not quiet.watching and not quiet.watchdog(math.inf)
    loop, events = make_loop("wall", horizon_samples=0)
    assert not loop.watching              # not armed
    loop.arm()
    loop.handle([sample(0)], 10.0, 0)
    now = loop.controller.stream.last_time_s
    assert loop.watching and not loop.watchdog(now + 0.001) and not loop.watchdog(now + 0.004)
    assert loop.watchdog(now + 0.007)            # no sample for 7 ms > 5 periods
    assert loop.controller.mode is Mode.FAULT and events == ["fault"]


def test_the_first_armed_sample_asks_for_the_plant_s_publishers_and_the_fit_follows_the_clock():
    loop, events = make_loop("plant")
    loop.arm()
    loop.handle([sample(0)], 10.0, 0)
    assert events == ["publishers"]
    loop.clock.publishers({("/", "plant")}, 0.0)
    loop.clock.answered(("/", "plant"), "lockstep", 0.0)
    loop.handle([sample(1)], 10.0, 0)
    assert events == ["publishers"] and not loop.clock.wall_watchdog


def test_the_report_counts_the_loop_s_answers():
    loop, _ = make_loop()
    loop.arm()
    for k in range(3):
        loop.handle([sample(k)], 10.0, 0)
    level, message, values = loop.judge((), "", "active", advance=False)
    assert values["commands"] == 3 and values["samples_processed"] == 3 and values["mode"] == "tracking"
    loop.disarm("inactive")
    level, message, values = loop.judge((), "", "inactive", advance=False)
    assert values["lifecycle_state"] == "inactive" and np.isfinite(values["last_voltage_v"])
