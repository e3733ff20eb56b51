"""Identification (chapter 6, section 7.6): sweep, hand-written N4SID, PEM, order choice, grey box."""
import math

import numpy as np
import pytest

from spindle_control.controller import measured_lag_s
from spindle_control.identification import (IdentificationError, StateSpaceModel, SweepConfig, choose_order,
                                            fit_pct, identify, n4sid, refine_pem, sweep_voltage_v)
from spindle_control.scenarios import appendix_b_model


def test_sweep_is_three_2s_chirps_and_aliases_back_and_forth():
    cfg = SweepConfig()
    u = sweep_voltage_v(cfg)
    assert u.size == 6000 and np.max(np.abs(u)) <= 25.0 + 1e-12
    assert np.allclose(u[:2000], u[2000:4000]) and np.allclose(u[:2000], u[4000:])   # "responses repeat every 2 s"
    # at 1 kHz the 500-1000 Hz half of each chirp is the mirror of the 0-500 Hz half (aliasing)
    k = np.arange(1, 999)
    assert np.allclose(u[1000 + k], u[1000 - k], atol=1e-6)


def test_n4sid_recovers_appendix_b_from_clean_data():
    m = appendix_b_model()
    u = sweep_voltage_v()
    y = m.simulate_um(u)
    a, b, c, _, sv = n4sid(u[:3000], y[:3000], 4)
    assert fit_pct(a, b, c, u[3000:], y[3000:]) > 99.9
    assert np.sort(np.abs(np.linalg.eigvals(a))) == pytest.approx(np.sort(np.abs(np.linalg.eigvals(m.a))), abs=1e-4)
    assert sv[4] < 1e-6 * sv[0]            # the data are exactly 4th order


def test_order_rule():
    assert choose_order({2: 74.3, 4: 96.0, 6: 96.84}) == 4        # thesis: +21.7 % to 4th, +0.84 % to 6th
    assert choose_order({2: 97.9, 4: 97.96, 6: 97.96}) == 2
    assert choose_order({2: 50.0, 4: 80.0, 6: 90.0}) == 6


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
    assert g is not None and 0.8e-3 <= g.delay_s <= 1.3e-3                # the rig's 1 ms dead time
    assert 1.5e-3 <= measured_lag_s(res.model) <= 2.6e-3                  # section 6.3: total lag ~2 ms
    assert np.max(np.abs(np.linalg.eigvals(res.model.a))) < 0.99
    for order, n4 in res.n4sid_fit_pct_by_order.items():      # PEM starts from N4SID and never loses fit
        if np.isfinite(n4):
            assert res.fit_pct_by_order[order] >= n4 - 0.05, (order, n4, res.fit_pct_by_order)


def test_prediction_error_refinement_improves_on_n4sid():
    """N4SID is only a starting point: with drifting (coloured) probe noise, and when the order is
    too low, minimising the output error moves the model closer to the true plant.  Judged against
    the noise-free response of the validation half."""
    from scipy import signal
    m = appendix_b_model()
    u = sweep_voltage_v()
    clean = m.simulate_um(u)
    noise = signal.lfilter([1.0], [1.0, -0.95], np.random.default_rng(0).normal(size=u.size))
    y = clean + 0.03 * np.std(clean) * noise
    for order, at_least_pct in ((4, 5.0), (2, 1.0)):
        a, b, c, _, _ = n4sid(u[:3000], y[:3000], order)
        a2, b2, c2 = refine_pem(u[:3000], y[:3000], a, b, c)[:3]
        before, after = fit_pct(a, b, c, u[3000:], clean[3000:]), fit_pct(a2, b2, c2, u[3000:], clean[3000:])
        assert after >= before + at_least_pct, (order, before, after)


def test_bad_data_refused():
    u = sweep_voltage_v()
    with pytest.raises(IdentificationError, match="NaN"):
        identify(u, np.r_[np.zeros(10), np.full(u.size - 10, math.nan)])
    with pytest.raises(IdentificationError, match="no response"):
        identify(u, np.zeros_like(u))
    with pytest.raises(IdentificationError, match="amplitude_v"):
        SweepConfig(amplitude_v=200.0)


def test_model_dict_roundtrip_and_validation():
    m = appendix_b_model()
    m2 = StateSpaceModel.from_dict(m.to_dict())
    assert np.allclose(m.a, m2.a) and np.allclose(m.f, m2.f)
    with pytest.raises(IdentificationError, match="NaN"):
        StateSpaceModel(np.full((2, 2), math.nan), [1, 0], [1, 0], [1, 0])
