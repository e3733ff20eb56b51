"""The simulated dial-gauge static run-out measurement (section 8.2 set-up, section 8.4 repeatability)."""
import math

import numpy as np
import pytest

from planer_bringup.cut_machine import TABLE_8_6_CUTTERHEAD, TABLE_8_7_CUTTERHEAD, Cutterhead
from planer_bringup.cutting import SECONDARY_LOOP_GAUGE, static_measurement
from planer_bringup.dial_gauge import DialGauge

pytestmark = pytest.mark.unit

TRUE = (0.0, -12.0, -2.0, 1.0)          # Table 8.7


@pytest.mark.parametrize("resolution_um", [1.0, 0.5, 2.0, 0.1])
def test_readings_are_on_the_graduation_and_within_the_error(resolution_um):
    gauge = DialGauge(resolution_um=resolution_um, error_um=2.0)
    errors = []
    for seed in range(200):
        reading = gauge.measure(TRUE, seed)
        steps = np.asarray(reading) / resolution_um
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
        errors.extend(r - t for r, t in zip(reading[1:], TRUE[1:]))
    errors = np.asarray(errors)
    assert gauge.max_error_um == 2.0 + 0.5 * resolution_um
    assert np.max(np.abs(errors)) <= gauge.max_error_um + 1e-9
    # the setting error is really drawn: it spans most of its range, both signs, about zero on average
    assert np.max(errors) > 1.5 and np.min(errors) < -1.5
    assert abs(np.mean(errors)) < 0.2


def test_error_free_gauge_reads_the_true_runouts_to_the_graduation():
    assert DialGauge(resolution_um=1.0, error_um=0.0).measure((0.0, -12.4, 2.6, 0.2), 5) == (0.0, -12.0, 3.0, 0.0)
    assert DialGauge(resolution_um=5.0, error_um=0.0).measure(TRUE, 0) == (0.0, -10.0, 0.0, 0.0)


def test_deterministic_per_seed_and_different_between_seeds():
    gauge = DialGauge(resolution_um=0.1, error_um=2.0)
    assert gauge.measure(TRUE, 3) == gauge.measure(TRUE, 3)
    assert gauge.measure(TABLE_8_7_CUTTERHEAD, 3) == gauge.measure(TRUE, 3)
    assert len({gauge.measure(TRUE, s) for s in range(10)}) == 10


def test_reference_knife_reads_zero_and_the_others_relative_to_it():
    gauge = DialGauge(resolution_um=1.0, error_um=0.0)
    head = Cutterhead("shifted", (5.0, -7.0, 3.0, 6.0), (60, 560, 1060, 1560), reference_knife=2)
    assert gauge.measure(head, 0) == (2.0, -10.0, 0.0, 3.0)
    assert gauge.measure(head.runout_um, 0, reference_knife=0) == (0.0, -12.0, -2.0, 1.0)
    noisy = DialGauge(resolution_um=1.0, error_um=3.0)
    for seed in range(50):
        assert noisy.measure(head, seed)[2] == 0.0
        assert noisy.measure(TRUE, seed)[0] == 0.0


def test_static_measurement_names_the_instrument_and_both_runouts():
    doc = static_measurement(TABLE_8_6_CUTTERHEAD, 0)
    assert doc["instrument"] == "dial gauge" and doc["resolution_um"] == 1.0 and doc["error_um"] == 2.0
    assert doc["true_runout_um"] == [0.0, 70.0]
    assert doc["measured_runout_um"] == list(DialGauge().measure(TABLE_8_6_CUTTERHEAD, 0))
    assert abs(doc["measured_runout_um"][1] - 70.0) <= doc["max_error_um"]
    assert SECONDARY_LOOP_GAUGE.error_um == 3.0 and SECONDARY_LOOP_GAUGE.resolution_um == 1.0


@pytest.mark.parametrize("kwargs, match", [
    ({"resolution_um": 0.0}, r"resolution_um = 0.0: expected a finite graduation > 0 um"),
    ({"resolution_um": -1.0}, r"resolution_um = -1.0: expected a finite graduation > 0 um"),
    ({"resolution_um": math.nan}, r"resolution_um = nan: expected a finite graduation > 0 um"),
    ({"resolution_um": "1"}, r"resolution_um = '1': expected a finite graduation > 0 um"),
    ({"error_um": -0.5}, r"error_um = -0.5: expected a finite setting error >= 0 um"),
    ({"error_um": math.inf}, r"error_um = inf: expected a finite setting error >= 0 um"),
])
def test_bad_gauge_settings_are_refused_with_the_expected_range(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DialGauge(**kwargs)


@pytest.mark.parametrize("runouts, seed, ref, match", [
    (TRUE, -1, None, r"seed = -1: expected an integer >= 0"),
    (TRUE, 1.5, None, r"seed = 1.5: expected an integer >= 0"),
    (TRUE, 0, 4, r"reference_knife = 4: expected an integer 0..3"),
    (TRUE, 0, -1, r"reference_knife = -1: expected an integer 0..3"),
    ((), 0, None, r"expected at least one knife"),
    ((0.0, math.nan), 0, None, r"each a finite run-out"),
    ("abc", 0, None, r"expected a sequence of finite numbers"),
])
def test_bad_measure_arguments_are_refused_with_the_expected_range(runouts, seed, ref, match):
    with pytest.raises(ValueError, match=match):
        DialGauge().measure(runouts, seed, reference_knife=ref)
