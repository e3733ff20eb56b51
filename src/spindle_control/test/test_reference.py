"""Run-out reference (section 7.1, eq. 7.1-7.6, Table 8.1): shape, frames, validation."""
import math

import numpy as np
import pytest

from spindle_control.reference import (CUTTERHEAD_RATIO, BandLimitedTarget, ReferenceError, ReferenceProfile,
                                       RunoutReference, sensor_to_actuator_um, table_8_1_reference)

pytestmark = pytest.mark.unit

TWO_PI = 2 * math.pi


def test_eq_6_1_matches_the_plant_convention():
    for xs, ys in ((1.0, 0.0), (0.3, -2.0), (-1.5, 4.0)):
        xa, ya = sensor_to_actuator_um(xs, ys)
        assert math.hypot(xa, ya) == pytest.approx(math.hypot(xs, ys))  # a rotation
    # a pure vertical motion v reads v / sqrt(2) on both probes
    assert sensor_to_actuator_um(1 / math.sqrt(2), 1 / math.sqrt(2))[1] == pytest.approx(1.0)


@pytest.mark.parametrize("rpm, fraction", [(2000, 0.004 / 0.0075), (3000, 0.6), (4000, 0.002 / 0.00375),
                                           (5000, 0.002 / 0.003)])
def test_table_8_1_rows(rpm, fraction):
    ref = table_8_1_reference(rpm)
    assert ref.runout_um == (6.0, 8.0, 5.0, 0.0)
    assert ref.knife_position_counts == (60, 560, 1060, 1560)
    assert ref.reference_knife == 3 and ref.pulse_shape == "trapezoidal"
    assert ref.pulse_width_fraction == pytest.approx(fraction)
    assert ref.rise_time_s == ref.fall_time_s == 0.001
    ref.validate(4, 2000, rpm)


def test_trapezoid_geometry_front_bearing_frame_and_midpoint():
    rpm = 2000.0
    ref = table_8_1_reference(rpm)
    prof = ReferenceProfile(ref, rpm)
    omega = TWO_PI * rpm / 60
    th1 = TWO_PI * 60 / 2000
    # point C: full amplitude, divided by the 1.26 cutterhead/front-bearing ratio (Table 6.1)
    assert prof.value_um(th1) == pytest.approx(6.0 / CUTTERHEAD_RATIO)
    # mean width 4 ms: half amplitude 2 ms either side of C; top 3 ms; base 5 ms
    assert prof.evaluate_um(np.array([th1 + omega * 0.002]))[0] == pytest.approx(0.5 * 6.0 / CUTTERHEAD_RATIO)
    assert prof.evaluate_um(np.array([th1 + omega * 0.0014]))[0] == pytest.approx(6.0 / CUTTERHEAD_RATIO)
    assert prof.evaluate_um(np.array([th1 + omega * 0.00251]))[0] == 0.0
    # the reference knife (0 um) has no pulse
    assert prof.value_um(TWO_PI * 1560 / 2000) == 0.0
    # advance: r(theta + advance)
    adv = omega * 0.002
    assert prof.value_um(th1 - adv, adv) == pytest.approx(prof.value_um(th1))


def test_rectangular_pulse_width_up_to_the_knife_spacing():
    ref = RunoutReference((0.0, 15.0, 4.0, 9.0), (0, 500, 1000, 1500), 0, "rectangular", 1.0)
    ref.validate(4, 2000, 600.0)
    prof = ReferenceProfile(ref, 600.0)
    # a full-width pulse train: the reference is the knife's run-out everywhere in its 90 deg sector
    assert prof.value_um(math.radians(90 + 44)) == pytest.approx(15 / CUTTERHEAD_RATIO)
    assert prof.value_um(math.radians(180 - 44)) == pytest.approx(4 / CUTTERHEAD_RATIO)


@pytest.mark.parametrize("kwargs, reason", [
    (dict(runout_um=(0.0, math.nan, 5.0, 0.0)), "NaN"),
    (dict(runout_um=(0.0, math.inf, 5.0, 0.0)), "not a finite"),
    (dict(runout_um=(0.0, 8.0, 5.0)), "wrong knife count"),
    (dict(knife_position_counts=(60, 560, 1060)), "knife positions"),
    (dict(knife_position_counts=(60, 560, 1060, 2000)), "0..1999"),
    (dict(knife_position_counts=(60, 560, 560, 1560)), "duplicate"),
    (dict(reference_knife=0), "0 by definition"),
    (dict(reference_knife=7), "reference_knife"),
    (dict(pulse_shape="sine"), "pulse_shape"),
    (dict(pulse_width_fraction=1.5), "360 deg / N"),
    (dict(pulse_width_fraction=0.0), "0 < w <= 1"),
    (dict(rise_time_s=-1e-3), "rise_time_s"),
    (dict(runout_um=(120.0, 8.0, 5.0, 0.0)), "beyond actuator reach"),    # 70 % of the TIR would stay
    (dict(pulse_width_fraction=0.9, rise_time_s=0.002, fall_time_s=0.002), "wider than"),
])
def test_bad_references_refused_with_reason(kwargs, reason):
    base = dict(runout_um=(6.0, 8.0, 5.0, 0.0), knife_position_counts=(60, 560, 1060, 1560), reference_knife=3,
                pulse_shape="trapezoidal", pulse_width_fraction=0.5, rise_time_s=0.001, fall_time_s=0.001)
    base.update(kwargs)
    ref = RunoutReference(**base)
    with pytest.raises(ReferenceError) as err:
        ref.validate(4, 2000, 3000.0, reach_um=18.0)
    assert isinstance(err.value, ValueError)
    assert reason in err.value.reason


def test_thesis_70_um_two_knife_runout_is_placed_not_refused():
    # Table 8.6: 70 um TIR, beyond the one-sided reach (55.6 um at the front bearing > 16 um) but within
    # the clipping limit once placed about a common offset (section 8.3: +-18 um at the front ring)
    reach = 0.9 * 150 * 0.133
    ref = RunoutReference((0.0, 70.0), (83, 1084), 0, "rectangular", 0.9)
    ref.validate(2, 2000, 1200.0, reach_um=reach)
    with pytest.raises(ReferenceError, match="beyond actuator reach"):
        ref.validate(2, 2000, 1200.0, reach_um=reach, max_clipped_fraction=0.3)   # 24.8 of the 70 um (35 %) stay


@pytest.mark.parametrize("rpm, harmonics", [(2000, 14), (4000, 7), (5000, 5)])
def test_band_limited_target_passes_through_every_knife(rpm, harmonics):
    prof = ReferenceProfile(table_8_1_reference(rpm), rpm)
    s = BandLimitedTarget(prof, harmonics).solve()
    h = np.arange(1, harmonics + 1)
    ka = prof.knife_angles_rad
    vals = s[0].real + np.real(np.exp(1j * np.outer(ka, h)) @ s[1:])
    assert vals == pytest.approx(prof.front_bearing_um, abs=1e-9)
    # and stays close to the reference on the pulse tops
    th = np.linspace(0, TWO_PI, 2000, endpoint=False)
    sig = s[0].real + np.real(np.exp(1j * np.outer(th, h)) @ s[1:])
    assert np.max(np.abs(sig - prof.evaluate_um(th))) < 0.6 * max(prof.front_bearing_um)
