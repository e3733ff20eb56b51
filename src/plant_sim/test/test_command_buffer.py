"""The driver's choice per period: fresh, predicted, held or zero; limits on what it makes up."""
import pytest

from plant_sim.command_buffer import FRESH, HELD, PREDICTED, ZERO, CommandBuffer

pytestmark = pytest.mark.unit


def _buffer(**kw):
    return CommandBuffer(**{"voltage_limit_v": 150.0, "slew_v_per_period": 100.0, "hold_periods": 5, **kw})


def test_fresh_command_is_applied_as_sent():
    b = _buffer()
    b.offer(7, -20.0, 20.0, [-21.0, -22.0], [21.0, 22.0])
    assert b.voltages_for(7) == (-20.0, 20.0, FRESH, 7)


def test_a_late_command_is_replaced_by_the_newest_prediction_for_that_sample():
    b = _buffer()
    b.offer(7, -20.0, 20.0, [-21.0, -22.0, -23.0], [21.0, 22.0, 23.0])
    b.voltages_for(7)
    assert b.voltages_for(8) == (-21.0, 21.0, PREDICTED, 7)
    assert b.voltages_for(9) == (-22.0, 22.0, PREDICTED, 7)
    # a command answering 8 arrives late (after period 8 closed): its horizon is newer, it wins for 10
    b.offer(8, -30.0, 30.0, [-31.0, -32.0], [31.0, 32.0])
    assert b.voltages_for(10) == (-32.0, 32.0, PREDICTED, 8)
    # older commands never replace a newer one
    assert not b.offer(7, 0.0, 0.0)


def test_horizon_used_up_falls_to_zero_through_the_slew_limit_and_counts_one_trip():
    b = _buffer()
    b.offer(0, -150.0, 150.0, [-150.0], [150.0])
    b.voltages_for(0)
    assert b.voltages_for(1)[2] == PREDICTED
    out = [b.voltages_for(n) for n in range(2, 6)]
    assert [o[2] for o in out] == [ZERO] * 4
    assert [o[1] for o in out] == [50.0, 0.0, 0.0, 0.0]          # 150 -> 0 V at 100 V per period
    assert b.watchdog_trips == 1
    b.offer(6, -10.0, 10.0)
    assert b.voltages_for(6)[2] == FRESH
    assert [b.voltages_for(n)[2] for n in (7, 8, 9, 10, 11)] == [HELD, HELD, HELD, HELD, ZERO]
    assert b.watchdog_trips == 2
    assert b.counters() == {"fresh": 2, "predicted": 1, "held": 4, "zero": 5, "driver_watchdog_trips": 2}


def test_predictions_are_clamped_and_slew_limited_like_commands():
    b = _buffer()
    b.offer(0, 0.0, 0.0, [-400.0, float("nan"), -400.0], [400.0, float("nan"), 400.0])
    b.voltages_for(0)
    assert b.voltages_for(1)[:2] == (-100.0, 100.0)               # slew from 0 V
    assert b.voltages_for(2)[:2] == (-100.0, 100.0)               # NaN: hold
    assert b.voltages_for(3)[:2] == (-150.0, 150.0)               # clamp to the rated range


def test_without_any_command_the_output_is_zero_and_no_trip_is_counted():
    b = _buffer()
    assert [b.voltages_for(n)[:3] for n in range(3)] == [(0.0, 0.0, ZERO)] * 3
    assert b.watchdog_trips == 0


def test_a_horizon_that_ends_at_0_v_is_no_trip():
    b = _buffer()
    b.offer(0, -5.0, 5.0, [0.0, 0.0], [0.0, 0.0])
    assert [b.voltages_for(n)[2] for n in range(5)] == [FRESH, PREDICTED, PREDICTED, ZERO, ZERO]
    assert b.watchdog_trips == 0


def test_disarmed_the_driver_ramps_to_0_v_whatever_it_holds_and_forget_drops_the_old_command():
    b = _buffer()
    b.offer(0, -150.0, 150.0, [-150.0] * 10, [150.0] * 10)
    b.voltages_for(0)
    out = [b.zero_for(n) for n in range(1, 4)]
    assert [o[:3] for o in out] == [(-50.0, 50.0, ZERO), (0.0, 0.0, ZERO), (0.0, 0.0, ZERO)]
    assert b.watchdog_trips == 0                                   # chosen, not a trip
    b.forget()
    assert b.voltages_for(4)[:3] == (0.0, 0.0, ZERO)               # the old horizon never applies again
    assert b.watchdog_trips == 0 and b.counters()["zero"] == 4


@pytest.mark.parametrize("kw", [{"voltage_limit_v": 0.0}, {"slew_v_per_period": float("nan")}, {"hold_periods": 0}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        _buffer(**kw)
