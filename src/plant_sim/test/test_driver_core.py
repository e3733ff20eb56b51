"""The driver core without ROS: a recording interface, the lock-step loop driven by offers, the bounds, the
disarmed path, stale commands, the lock-step timeout and the parameter checks."""
import math

import pytest

from plant_sim.command_buffer import FRESH, PREDICTED, ZERO
from plant_sim.driver_core import DriverConfig, DriverCore, DriverParameterError
from plant_sim.hardware_interface import HardwareInterface, SensorReading

pytestmark = pytest.mark.unit


class Recorder(HardwareInterface):
    """Applies nothing: records what it was written; its probe reads the sample count."""

    simulated = True

    def __init__(self, period_s=1e-3, limit_v=150.0):
        self.period_s, self.voltage_limit_v = period_s, limit_v
        self.written, self.active = [], None

    def read(self):
        k = len(self.written)
        vb, vd = self.written[-1] if self.written else (0.0, 0.0)
        return SensorReading(k * self.period_s, k % 2000, 0, False, math.nan, float(k), 0.0, 3000.0, vb, vd)

    def write(self, voltage_b_v, voltage_d_v):
        self.written.append((voltage_b_v, voltage_d_v))

    def activate(self):
        self.active = True

    def deactivate(self):
        self.active = False


def _core(**config):
    hw, published = Recorder(), []
    core = DriverCore(hw, DriverConfig(**config), lambda s, late: published.append(s))
    return core, hw, published


def test_each_answer_closes_its_period_in_lock_step_and_the_next_sample_says_what_was_applied():
    core, hw, published = _core()
    core.arm()
    assert hw.active
    core.publish_sample()
    for k in range(5):
        assert core.offer(k, -float(k), float(k)) == "answered"
    assert hw.written == [(-float(k), float(k)) for k in range(5)]
    assert [s.index for s in published] == list(range(6))
    assert [(s.applied_source, s.applied_command_index) for s in published[1:]] == [(FRESH, k) for k in range(5)]
    assert published[3].reading.applied_voltage_d_v == 2.0 and core.missed == 0


def test_voltages_beyond_the_rated_range_are_clamped_and_counted_before_the_interface_sees_them():
    core, hw, _ = _core()
    core.arm()
    core.publish_sample()
    core.offer(0, -400.0, 400.0)
    assert hw.written == [(-150.0, 150.0)] and core.counters()["clamped_commands"] == 2


def test_disarmed_the_interface_gets_0_v_through_the_slew_limit_and_answers_still_close_periods():
    core, hw, _ = _core(slew_limit_v_per_s=1e4)          # 10 V per period
    core.arm()
    core.publish_sample()
    core.offer(0, -50.0, 50.0)
    core.disarm()
    assert hw.active is False
    for k in range(1, 8):
        assert core.offer(k, -50.0, 50.0) == "ignored"
    assert [d for _, d in hw.written] == [50.0, 40.0, 30.0, 20.0, 10.0, 0.0, 0.0, 0.0]
    assert core.ignored_commands == 7 and core.applied_source == ZERO


def test_stale_and_future_commands_are_counted_never_applied():
    core, hw, _ = _core()
    core.arm()
    core.publish_sample()
    core.offer(0, 0.0, 1.0)
    assert core.offer(0, 0.0, 99.0) == "stale"                 # a duplicate
    assert core.offer(5, 0.0, 99.0) == "stale"                 # a sample not published yet
    assert core.stale_commands == 2 and hw.written == [(0.0, 1.0)]


def test_a_lock_step_timeout_takes_the_horizon_and_counts_a_miss(monkeypatch):
    core, hw, _ = _core(lockstep_timeout_s=0.01)
    core.arm()
    core.lockstep_tick(lambda: True, lambda: None)             # the first sample, once a controller listens
    core.offer(0, -1.0, 1.0, (-2.0, -3.0), (2.0, 3.0))
    now = [core.last_publish_wall + 1.0]
    monkeypatch.setattr("plant_sim.driver_core.time.monotonic", lambda: now[0])
    core._watchdog_wall = now[0]                               # watched all along: no stall
    core.lockstep_tick(lambda: True, lambda: None)
    assert hw.written[-1] == (-2.0, 2.0) and core.applied_source == PREDICTED and core.missed == 1


def test_bad_parameters_and_a_rig_in_lock_step_are_refused_naming_them():
    with pytest.raises(DriverParameterError, match="parameter mode = 'fast'"):
        DriverConfig(mode="fast")
    with pytest.raises(DriverParameterError, match="command_timeout_periods"):
        DriverConfig(command_timeout_periods=0)

    class Rig(Recorder):
        simulated = False

    with pytest.raises(DriverParameterError, match="lock-step needs a simulated interface"):
        DriverCore(Rig(), DriverConfig(), lambda s, late: None)
    with pytest.raises(DriverParameterError, match="period_s"):
        DriverCore(Recorder(period_s=2e-3), DriverConfig(), lambda s, late: None)
