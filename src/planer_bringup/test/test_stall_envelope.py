"""A 300 ms controller stall during a 1 % speed step (imbalance cancellation, lock-step): with the
driver's envelope the vibration never grows past the uncontrolled level's transient, without it the
stale prediction amplifies it (docs/envelope.md)."""
import pytest

from planer_bringup import scenarios
from planer_bringup.stall_envelope import run_stall

pytestmark = pytest.mark.scenario


@pytest.fixture(scope="module")
def rig_model():
    return scenarios.identify_on_machine("rig", 0)


@pytest.mark.parametrize("rpm", [3000.0, 5000.0])
def test_a_stall_during_a_speed_step_stays_at_or_below_the_uncontrolled_level(rig_model, rpm):
    r = run_stall(rpm, rig_model, rules=True)
    assert r["envelope"]["predictions_ended_speed"] == 1 and r["periods"]["predicted"] <= 1
    # the cancellation stops at once: the spindle swings out to its uncontrolled orbit (2 % covers the
    # transient of that switch, measured 0-1 %), and never beyond it after the controller is back
    assert r["peak_during_stall_um"] <= 1.02 * r["uncontrolled_um"], r
    assert r["peak_after_stall_um"] < 0.15 * r["uncontrolled_um"], r
    assert r["last_revolution_um"] < 2.0 * r["controlled_before_um"], r


def test_without_the_envelope_the_stale_prediction_amplifies_at_5000_rpm(rig_model):
    r = run_stall(5000.0, rig_model, rules=False)
    assert r["periods"]["predicted"] == 300
    assert r["peak_during_stall_um"] > 1.2 * r["uncontrolled_um"], r       # about 90 deg out of phase at the end
