"""The controller's check that the driver reports the voltages it applied."""
import pytest

from spindle_control.applied_reports import FRESH, HELD, PREDICTED, ZERO, AppliedReportMonitor

pytestmark = pytest.mark.unit


def _honest(mon, k, u=10.0, source=FRESH, m=None):
    return mon.judge(k, k - 1 if m is None else m, source, u, k - 1, u)


def test_an_honest_driver_is_trusted_fresh_predicted_held_or_zero():
    mon = AppliedReportMonitor()
    for k in range(1, 200):
        source = (FRESH, PREDICTED, HELD, ZERO)[k % 4]
        m = k - 1 if source == FRESH else (k - 3 if source != ZERO else -1)
        assert _honest(mon, k, source=source, m=m)
    assert mon.changes == 0


def test_fields_left_at_their_defaults_are_noticed_within_10_samples_and_reports_taken_back_after_10():
    mon = AppliedReportMonitor(window=10)
    verdicts = [mon.judge(k, 0, FRESH, 0.0, k - 1, 12.0) for k in range(1, 30)]
    assert verdicts.index(False) == 9 and mon.changed_after == 10 and not verdicts[-1]
    assert "applied" in mon.problem and "applied_command_index" in mon.report and "commanded" in mon.report
    back = [_honest(mon, k) for k in range(30, 45)]
    assert back.index(True) == 9 and back[-1] and mon.changes == 2 and mon.changed_after == 39


def test_a_fresh_report_with_another_voltage_or_a_command_from_the_future_does_not_follow():
    mon = AppliedReportMonitor(window=3)
    assert mon.judge(1, 0, FRESH, 0.0, 0, 25.0) and mon.judge(2, 1, FRESH, 3.0, 1, 25.0)
    assert not mon.judge(3, 2, FRESH, 24.0, 2, 25.5) and "commanded" in mon.problem   # the third in a row
    mon = AppliedReportMonitor(window=1)
    assert not mon.judge(5, 9, PREDICTED, 0.0, 4, 0.0) and "not sent yet" in mon.problem


def test_only_samples_after_an_answer_are_judged():
    mon = AppliedReportMonitor(window=1)
    assert mon.judge(5, 0, FRESH, 0.0, None, None)           # nothing answered yet
    assert mon.judge(7, 0, FRESH, 0.0, 5, 1.0)               # sample 6 was not answered (catch-up)


@pytest.mark.parametrize("kw", [{"window": 0}, {"tolerance_v": float("nan")}])
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        AppliedReportMonitor(**kw)
