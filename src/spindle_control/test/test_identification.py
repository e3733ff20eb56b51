"""Identification (chapter 6, section 7.6): sweep, hand-written N4SID, PEM, order choice, grey box."""
import math

import numpy as np
import pytest

from spindle_control.identification import choose_order, identify
from spindle_control.plant_model import IdentificationError, StateSpaceModel
from spindle_control.subspace import fit_pct, n4sid, refine_pem
from spindle_control.sweep import SweepConfig, sweep_voltage_v

from planer_tools import thesis_reference

pytestmark = pytest.mark.unit


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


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
