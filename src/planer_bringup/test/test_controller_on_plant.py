"""The controller on the simulated plant: identification, reach placement and the first sweep.

Controller behaviour that needs a plant in the loop (the lock-step Harness of ``planer_bringup.scenarios``);
the controller's own unit tests live in ``spindle_control/test``.
"""
import numpy as np
import pytest

from planer_bringup import scenarios
from planer_bringup.scenarios import Harness
from spindle_control.controller import ControllerConfig, Mode, Sample, SpindleController
from spindle_control.design import measured_lag_s
from spindle_control.plant_model import IdentificationError
from spindle_control.sweep import SweepConfig
from spindle_control.reference import CUTTERHEAD_RATIO, table_8_1_reference

pytestmark = pytest.mark.scenario

R = CUTTERHEAD_RATIO


def _past_a_boundary(ctl, rpm, periods=60):
    """Feed ``periods`` samples at ``rpm`` with the index seen (a revolution boundary goes by)."""
    count = 0.0
    for k in range(1, periods + 1):
        count = (count + 2000 * rpm / 60 * 1e-3) % 2000
        ctl.update(Sample(k, int(count), True, 0.0, 0.0, rpm, k * 1e-3))


def test_appendix_b_plant_identifies_as_4th_order(appendix_b_identification):
    res = appendix_b_identification
    assert res.order == 4
    assert 94.0 <= res.fit_pct_by_order[4] <= 99.9                # thesis: 94-96 %
    assert res.fit_pct_by_order[2] < res.fit_pct_by_order[4] - 10
    assert res.model.dc_gain_um_per_v() == pytest.approx(0.0751, rel=0.03)


def test_rig_identification(rig_identification):
    res = rig_identification
    assert set(res.fit_pct_by_order) == {2, 4, 6}
    assert res.model.fit_pct > 95.0
    assert res.model.dc_gain_um_per_v() == pytest.approx(0.133, rel=0.15)   # small-signal gain, hysteresis
    g = res.inter_sample
    assert g is not None and g.phases == 10                               # the probes read at 10 kHz
    assert 1.0e-3 <= g.delay_s(0.05) <= 1.4e-3        # the rig's 1 ms dead time, amplifier and mode rise
    assert 1.5e-3 <= measured_lag_s(res.model) <= 2.6e-3                  # section 6.3: total lag ~2 ms
    assert np.max(np.abs(np.linalg.eigvals(res.model.a))) < 0.99
    for order, n4 in res.n4sid_fit_pct_by_order.items():      # PEM starts from N4SID and never loses fit
        if np.isfinite(n4):
            assert res.fit_pct_by_order[order] >= n4 - 0.05, (order, n4, res.fit_pct_by_order)


def test_controller_places_table_8_6_and_reports_it(rig_identification):
    # the rig's identified plant: about 16 um of reach at the front bearing (the Appendix B model: 10 um)
    ctl = SpindleController(ControllerConfig(knife_count=2), rig_identification.model)
    ctl.prepare_speed(2400.0)
    reach = ctl.reach_um()
    assert 10.0 < reach < 25.0
    ctl.set_reference(table_8_1_reference(2400.0, (83, 1084), (0.0, 70.0)))        # accepted, not refused
    _past_a_boundary(ctl, 2400.0)
    st = ctl.status()
    assert st.rejected_references == 0 and ctl.reference is not None
    assert st.reference_offset_um == pytest.approx(-35.0)
    assert st.reference_clipped_um == pytest.approx((35.0 - reach * R, -(35.0 - reach * R)))
    assert st.reference_residual_tir_um == pytest.approx(70.0 - 2 * reach * R)
    assert ctl.placement.placed_um == pytest.approx((-reach, reach))


@pytest.mark.parametrize("proud_um", [30.0, -30.0])
def test_closed_loop_tracks_the_offset_without_saturating(rig_identification, proud_um):
    """A two-knife head whose 30 um knife fits the two-sided reach only with an offset (23.8 um at the front
    bearing > reach ~16.4 um): on the simulated rig at 2400 rpm the knives keep their 30 um difference
    (Table 8.2's error measure, under 2 %) and the whole cutterhead sits at the common offset (within the
    probe drift, section 8.4: +-2 um); the integrator and the learning hold the offset without a single
    clamp or slew event."""
    rpm = 2400.0
    ref = table_8_1_reference(rpm, (83, 1084), (0.0, proud_um))
    cfg = scenarios.preset_controller_config("rig", knife_count=2)
    reach = SpindleController(cfg, rig_identification.model).reach_um()
    offset_um = (np.sign(proud_um) * reach - proud_um / R) * R           # the smallest shift, cutterhead
    assert abs(offset_um) > 5.0
    out = scenarios.run_tracking(rpm, "rig", 0, rig_identification, config=cfg, reference=ref)
    assert out["saturation_count"] == 0 and out["peak_voltage_v"] < 150.0
    assert out["average_error_pct"] < 2.0
    assert out["reference_knife_level_um"] == pytest.approx(offset_um, abs=1.0)
    assert out["pulses"][0]["measured_absolute_um"] == pytest.approx(proud_um + offset_um, abs=1.0)


def test_idle_without_model_and_identification_flow():
    ctl = SpindleController(ControllerConfig())
    assert ctl.mode is Mode.IDLE
    h = Harness("appendix-b", 600.0, 0, ctl)
    h.run(10)
    assert ctl.status().last_voltage_v == 0.0
    ctl.start_identification(SweepConfig(duration_s=2.0))
    assert ctl.mode is Mode.IDENTIFYING
    with pytest.raises(IdentificationError):
        ctl.start_identification()
    h.run(2005)
    assert ctl.identification_pending and ctl.mode is Mode.IDENTIFYING
    res = ctl.finish_identification()
    st = ctl.status()
    assert st.mode is Mode.TRACKING and st.model_revision == 1 and st.gain_revision == 1
    assert res.order in (2, 4, 6) and res.model.fit_pct > 80
