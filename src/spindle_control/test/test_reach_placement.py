"""Placing the run-out reference within the actuators' two-sided reach (reference.place_within_reach):
unchanged when it fits, the smallest common offset when only the span fits, centred and clipped beyond."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spindle_control.controller import ControllerConfig, ControllerConfigError, Sample, SpindleController
from spindle_control.reference import (CUTTERHEAD_RATIO, ReferenceError, ReferenceProfile, RunoutReference,
                                       place_within_reach, table_8_1_reference)

from planer_tools import thesis_reference
from spindle_control.plant_model import StateSpaceModel

pytestmark = pytest.mark.unit


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")

R = CUTTERHEAD_RATIO
TWO_PI = 2 * math.pi


def test_references_that_fit_are_unchanged():
    pl = place_within_reach((0.0, -12.0, -2.0, 1.0), 16.0)            # Table 8.7
    assert pl.offset_um == 0.0 and pl.offset_cutterhead_um == 0.0
    assert pl.placed_um == tuple(e / R for e in (0.0, -12.0, -2.0, 1.0))
    assert pl.clipped_um == (0.0,) * 4 and pl.residual_tir_um == pytest.approx(0.0, abs=1e-12)


def test_span_that_fits_gets_the_smallest_offset():
    # 30 um proud knife: 23.8 um at the front bearing > 16 um, span 23.8 < 32: shift down by 7.8 um
    pl = place_within_reach((0.0, 30.0), 16.0)
    assert pl.offset_um == pytest.approx(16.0 - 30.0 / R)
    assert pl.placed_um == pytest.approx((16.0 - 30.0 / R, 16.0))
    assert pl.residual_tir_um == pytest.approx(0.0, abs=1e-12) and pl.clipped_um == pytest.approx((0.0, 0.0))
    # the other side: a short knife needs the spindle up
    pl = place_within_reach((0.0, -30.0, -5.0), 16.0)
    assert pl.offset_um == pytest.approx(-16.0 + 30.0 / R)
    assert min(pl.placed_um) == pytest.approx(-16.0) and max(pl.placed_um) < 16.0


def test_table_8_6_is_centred_and_clipped_like_the_thesis():
    # section 8.3: the short knife down and the proud knife up by the same amount (+-18 um at the front ring)
    reach = 18.0
    pl = place_within_reach((0.0, 70.0), reach)
    assert pl.placed_um == pytest.approx((-18.0, 18.0))
    assert pl.offset_cutterhead_um == pytest.approx(-35.0)
    assert pl.residual_tir_um == pytest.approx(70.0 - 36.0 * R)          # 24.6 um (the thesis: "about 46" fixed)
    assert pl.clipped_um == pytest.approx((35.0 - 18.0 * R, -(35.0 - 18.0 * R)))
    assert pl.residual_runout_um == pytest.approx((18.0 * R, 70.0 - 18.0 * R))
    assert pl.clipped_fraction == pytest.approx((70.0 - 36.0 * R) / 70.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-200, 200), min_size=1, max_size=8), st.floats(0.5, 40))
def test_placement_properties(others, reach):
    e = (0.0, *others)                                    # the reference knife is 0 (eq. 7.1)
    pl = place_within_reach(e, reach)
    placed = np.array(pl.placed_um)
    wanted = np.array(e) / R
    assert np.all(np.abs(placed) <= reach + 1e-9)
    span = wanted.max() - wanted.min()
    # residual TIR: 0 when the span fits, else exactly what the range cannot take
    assert pl.residual_tir_um == pytest.approx(max(0.0, R * (span - 2 * reach)), abs=1e-7)
    if np.all(np.abs(wanted) <= reach):
        assert pl.offset_um == 0.0
    elif span <= 2 * reach:
        # the smallest offset: one knife ends on the edge of the range, nothing is clipped
        assert np.max(np.abs(placed)) == pytest.approx(reach)
        assert placed - wanted == pytest.approx(np.full(len(e), pl.offset_um), abs=1e-9)
        assert abs(pl.offset_um) == pytest.approx(max(wanted.max() - reach, -reach - wanted.min()))
    else:
        # centred: both ends clipped by the same amount, knives inside the range keep their differences
        assert placed.max() == pytest.approx(reach) and placed.min() == pytest.approx(-reach)
        clip = np.array(pl.clipped_um)
        assert -clip.min() == pytest.approx(clip.max(), abs=1e-7)
        inside = np.abs(wanted + pl.offset_um) < reach - 1e-9
        assert np.all(np.abs(clip[inside]) < 1e-9)


def test_bad_reach_refused():
    with pytest.raises(ReferenceError, match="reach_um"):
        place_within_reach((0.0, 1.0), math.nan)
    with pytest.raises(ControllerConfigError, match="max_clipped_fraction"):
        ControllerConfig(max_clipped_fraction=1.5)


def test_profile_pulses_are_the_placed_targets_about_the_nominal_position():
    rpm = 2400.0
    ref = table_8_1_reference(rpm, (83, 1084), (0.0, 70.0))
    prof = ReferenceProfile(ref, rpm, reach_um=16.0)
    th = np.array([TWO_PI * 83 / 2000, TWO_PI * 1084 / 2000])
    assert prof.evaluate_um(th) == pytest.approx([-16.0, 16.0])          # the reference knife now has a pulse
    # between the pulses the spindle is at its nominal position (eq. 7.6 about 0)
    assert prof.evaluate_um(np.array([th[0] + math.pi / 2]))[0] == 0.0
    assert prof.placement.offset_cutterhead_um == pytest.approx(-35.0)
    # without a reach: the pulses as received (one-sided, eq. 7.1)
    raw = ReferenceProfile(ref, rpm)
    assert raw.placement is None and raw.evaluate_um(th) == pytest.approx([0.0, 70.0 / R])


def _past_a_boundary(ctl, rpm, periods=60):
    """Zero probe readings with the index seen, long enough for a reference switch (revolution boundary)."""
    count = 0.0
    for k in range(1, periods + 1):
        count = (count + 2000 * rpm / 60 * 1e-3) % 2000
        ctl.update(Sample(k, int(count), True, 0.0, 0.0, rpm, k * 1e-3))


def test_controller_tracks_a_fitting_four_knife_reference_as_received():
    ctl = SpindleController(ControllerConfig(), appendix_b_model())
    ref = table_8_1_reference(3000.0, (60, 560, 1060, 1560), (0.0, -12.0, -2.0, 1.0))
    ctl.prepare_speed(3000.0)
    ctl.set_reference(ref)
    _past_a_boundary(ctl, 3000.0)
    assert ctl.reference is ref
    assert np.array_equal(ctl.schedule.profile.table_um, ReferenceProfile(ref, 3000.0).table_um)
    st = ctl.status()
    assert st.reference_offset_um == 0.0 and st.reference_residual_tir_um == 0.0
    assert st.reference_clipped_um == (0.0,) * 4


def test_controller_refuses_what_it_would_mostly_clip():
    ctl = SpindleController(ControllerConfig(knife_count=2), appendix_b_model())
    with pytest.raises(ReferenceError, match="beyond actuator reach"):
        ctl.set_reference(RunoutReference((0.0, 200.0), (83, 1084), 0))
    assert ctl.status().rejected_references == 1
    strict = SpindleController(ControllerConfig(knife_count=2, max_clipped_fraction=0.0), appendix_b_model())
    with pytest.raises(ReferenceError, match="stay uncorrected"):
        strict.set_reference(RunoutReference((0.0, 70.0), (83, 1084), 0))


