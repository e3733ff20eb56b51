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
    b.offer(0, 0.0, 0.0, [-400.0, -100.0, -400.0], [400.0, 100.0, 400.0])
    b.voltages_for(0)
    assert b.voltages_for(1)[:2] == (-100.0, 100.0)               # slew from 0 V
    assert b.voltages_for(2)[:2] == (-100.0, 100.0)
    assert b.voltages_for(3)[:2] == (-150.0, 150.0)               # clamp to the rated range
    # a NaN entry no longer means "hold": the horizon is refused whole (the envelope tests below)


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


# --- the envelope: the driver bounds in amplitude and in time whatever it is sent
INF = float("inf")


def test_a_horizon_longer_than_the_cap_is_cut_there_and_counted():
    b = _buffer(max_horizon_periods=10)
    b.offer(0, -5.0, 5.0, [-5.0] * 5000, [5.0] * 5000)
    sources = [b.voltages_for(n)[2] for n in range(0, 40)]
    assert sources.count(PREDICTED) == 10 and sources[11:] == [ZERO] * 29
    assert b.envelope_counters()["horizons_cut"] == 1
    assert max(abs(b.voltages_for(n)[1]) for n in range(40, 45)) == 0.0


def test_no_cap_when_none_and_no_prediction_at_all_with_a_cap_of_0():
    b = _buffer(max_horizon_periods=None)
    b.offer(0, 0.0, 0.0, [0.0] * 700, [1.0] * 700)
    assert [b.voltages_for(n)[2] for n in range(701)].count(PREDICTED) == 700
    b = _buffer(max_horizon_periods=0)
    b.offer(0, -5.0, 5.0, [-5.0] * 50, [5.0] * 50)
    assert [b.voltages_for(n)[2] for n in range(6)] == [FRESH, HELD, HELD, HELD, HELD, ZERO]
    assert b.envelope_counters()["horizons_cut"] == 1


@pytest.mark.parametrize("bad", [INF, -INF, float("nan")])
def test_a_horizon_with_a_non_finite_entry_is_refused_whole_and_the_commands_own_voltage_used(bad):
    b = _buffer()
    hd = [5.0] * 20
    hd[10] = bad
    b.offer(3, -5.0, 5.0, [-5.0] * 20, hd)
    out = [b.voltages_for(n) for n in range(3, 12)]
    assert [o[2] for o in out] == [FRESH, HELD, HELD, HELD, HELD, ZERO, ZERO, ZERO, ZERO]
    assert max(abs(o[1]) for o in out) == 5.0                    # never more than the finite voltages sent
    assert b.envelope_counters()["horizons_refused"] == 1
    assert "horizon_voltage_d_v[10]" in b.last_refusal and "command 3" in b.last_refusal


def test_a_command_with_a_non_finite_voltage_is_refused_held_then_zero():
    b = _buffer()
    b.offer(0, -20.0, 20.0)
    b.voltages_for(0)
    assert b.offer(1, -INF, INF, [-1.0] * 10, [1.0] * 10)
    out = [b.voltages_for(n) for n in range(1, 8)]
    assert [o[2] for o in out] == [HELD, HELD, HELD, HELD, ZERO, ZERO, ZERO]
    assert [o[1] for o in out] == [20.0] * 4 + [0.0] * 3
    assert b.envelope_counters()["commands_refused"] == 1 and "not finite" in b.last_refusal
    assert not b.offer(1, -1.0, 1.0)                               # still the newest: a repeat is stale


def test_predictions_end_when_the_measured_speed_leaves_the_commands_speed():
    b = _buffer(max_speed_deviation_pct=0.5)
    b.offer(0, -10.0, 10.0, [-10.0] * 100, [10.0] * 100, speed_rpm=5000.0)
    assert b.voltages_for(0, 5000.0)[2] == FRESH
    assert [b.voltages_for(n, 5020.0)[2] for n in (1, 2)] == [PREDICTED, PREDICTED]   # 0.4 %: within
    out = [b.voltages_for(n, 5050.0) for n in range(3, 10)]                           # 1 %: ends at once
    assert [o[2] for o in out] == [HELD, HELD, HELD, HELD, ZERO, ZERO, ZERO]
    assert b.voltages_for(10, 5000.0)[2] == ZERO                   # back within: still ended for this command
    assert b.envelope_counters()["predictions_ended_speed"] == 1 and b.watchdog_trips == 1


def test_without_the_commands_speed_the_speed_of_the_answered_sample_is_the_reference():
    b = _buffer(max_speed_deviation_pct=0.5)
    b.offer(0, -10.0, 10.0, [-10.0] * 100, [10.0] * 100, 0.0, 3000.0)     # speed_rpm 0 = unknown
    b.voltages_for(0, 3000.0)
    assert b.voltages_for(1, 3010.0)[2] == PREDICTED
    assert b.voltages_for(2, 3030.0)[2] == HELD
    b = _buffer()
    b.offer(0, -10.0, 10.0, [-10.0] * 100, [10.0] * 100)                  # no speed at all: no speed rule
    assert [b.voltages_for(n, 2000.0 + n)[2] for n in range(3)] == [FRESH, PREDICTED, PREDICTED]
    b = _buffer()
    b.offer(0, -10.0, 10.0, [-10.0] * 100, [10.0] * 100, speed_rpm=3000.0)
    b.voltages_for(0)
    assert b.voltages_for(1, float("nan"))[2] == HELD              # an invalid measured speed ends them too


def test_predictions_end_when_a_probe_reading_passes_the_limit():
    b = _buffer(probe_limit_um=20.0)
    b.offer(0, -10.0, 10.0, [-10.0] * 100, [10.0] * 100, speed_rpm=3000.0)
    b.voltages_for(0, 3000.0, 5.0)
    assert b.voltages_for(1, 3000.0, 19.9)[2] == PREDICTED
    assert b.voltages_for(2, 3000.0, -20.5)[2] == HELD
    assert b.envelope_counters()["predictions_ended_probe"] == 1
    b.offer(3, -1.0, 1.0, [-1.0] * 10, [1.0] * 10, speed_rpm=3000.0)   # a newer command predicts again
    b.voltages_for(3, 3000.0, 25.0)                                 # fresh: the rule is for predictions only
    assert b.voltages_for(4, 3000.0, 1.0)[2] == PREDICTED


@pytest.mark.parametrize("kw", [{"max_horizon_periods": -1}, {"max_horizon_periods": 2.5},
                                {"max_speed_deviation_pct": 0.0}, {"probe_limit_um": float("nan")}])
def test_bad_envelope_settings_are_refused(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        _buffer(**kw)
