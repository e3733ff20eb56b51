"""The identified model's ZOH equivalent between the samples: exact for a ZOH-sampled continuous plant."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from spindle_control.inter_sample import InterSampleModel
from spindle_control.plant_model import IdentificationError, StateSpaceModel
from spindle_control.zoh_equivalent import MODEL_SOURCE, fractional_transition, zoh_inter_sample_model

pytestmark = pytest.mark.unit

TS, M = 1e-3, 10


def _continuous(mode_hz=320.0, zeta=0.12, lag_s=2.5e-4, gain=0.12):
    """Amplifier lag into one mode: x' = Ac x + Bc u, y = C x (a plant below the Nyquist frequency)."""
    w = 2 * math.pi * mode_hz
    ac = np.array([[-1.0 / lag_s, 0.0, 0.0], [0.0, 0.0, 1.0], [w * w * gain, -w * w, -2 * zeta * w]])
    bc = np.array([[1.0 / lag_s], [0.0], [0.0]])
    return ac, bc, np.array([[0.0, 1.0, 0.0]])


def _zoh(ac, bc, t):
    """(e^{Ac t}, int_0^t e^{Ac s} ds Bc) by the augmented exponential."""
    n = ac.shape[0]
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n:] = ac * t, bc * t
    e = expm(big)
    return e[:n, :n], e[:n, n:]


def _discrete(ac, bc, c):
    a, b = _zoh(ac, bc, TS)
    return StateSpaceModel(a, b, c, b.copy(), TS, 99.0, "test")


def test_taps_are_the_continuous_plants_response_at_every_instant():
    ac, bc, c = _continuous()
    g = zoh_inter_sample_model(_discrete(ac, bc, c), M, taps=40)
    assert isinstance(g, InterSampleModel) and g.source == MODEL_SOURCE and g.taps.shape == (M, 40)
    a, b = _zoh(ac, bc, TS)
    for j in range(1, M + 1):
        phi, gam = _zoh(ac, bc, j * TS / M)
        want = [(c @ gam).item()] + [(c @ phi @ np.linalg.matrix_power(a, m - 1) @ b).item() for m in range(1, 40)]
        assert np.allclose(g.taps[j - 1], want, rtol=0, atol=1e-12), j


def test_last_instant_is_the_models_own_impulse_response():
    ac, bc, c = _continuous(mode_hz=450.0, zeta=0.05)
    model = _discrete(ac, bc, c)
    g = zoh_inter_sample_model(model, M)
    imp = [(model.c @ np.linalg.matrix_power(model.a, m) @ model.b).item() for m in range(g.taps.shape[1])]
    assert np.allclose(g.taps[-1], imp, atol=1e-12)
    assert abs(np.sum(g.taps[-1]) - model.dc_gain_um_per_v()) < 1e-4 * abs(model.dc_gain_um_per_v())


def test_ends_of_the_period():
    ac, bc, c = _continuous()
    a = _discrete(ac, bc, c).a
    phi0, psi0 = fractional_transition(a, 0.0)
    phi1, psi1 = fractional_transition(a, 1.0)
    assert np.allclose(phi0, np.eye(3)) and np.allclose(psi0, 0.0, atol=1e-12)
    assert np.allclose(phi1, a, atol=1e-12) and np.allclose(psi1, np.eye(3), atol=1e-12)


def test_real_negative_eigenvalue_is_the_mean_of_the_two_nyquist_branches():
    a = np.diag([-0.64, 0.3])
    phi, psi = fractional_transition(a, 0.5)
    assert abs(phi[0, 0]) < 1e-12                       # |lambda|^r cos(pi r) at r = 1/2
    assert abs(phi[1, 1] - math.sqrt(0.3)) < 1e-12
    assert abs(psi[0, 0] - (0.0 - 1.0) / (-0.64 - 1.0)) < 1e-12
    phi, _ = fractional_transition(a, 0.25)
    assert abs(phi[0, 0] - 0.64 ** 0.25 * math.cos(math.pi / 4)) < 1e-12
    assert np.all(np.isreal(phi))


def test_unstable_or_defective_models_are_refused():
    ac, bc, c = _continuous()
    m = _discrete(ac, bc, c)
    with pytest.raises(IdentificationError, match="not stable"):
        zoh_inter_sample_model(StateSpaceModel(m.a * 1.5, m.b, m.c, m.b, TS, 99.0, "x"))
    with pytest.raises(IdentificationError, match="diagonal"):
        fractional_transition(np.array([[0.5, 1.0], [0.0, 0.5]]), 0.5)
    with pytest.raises(IdentificationError, match="ratio"):
        fractional_transition(m.a, 1.5)


def test_source_survives_the_record():
    ac, bc, c = _continuous()
    g = zoh_inter_sample_model(_discrete(ac, bc, c), M)
    back = InterSampleModel.from_dict(g.to_dict())
    assert back.source == MODEL_SOURCE and np.array_equal(back.taps, g.taps)


def _appendix_b():
    from planer_tools import thesis_reference
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


@pytest.mark.parametrize("rpm, blind, full", [(2000.0, 3, 14), (3000.0, 2, 9), (4000.0, 2, 7), (5000.0, 2, 5)])
def test_without_an_inter_sample_model_the_learned_band_is_narrowed_on_request(rpm, blind, full):
    from spindle_control.controller import SpindleController
    from spindle_control.controller_config import ControllerConfig
    model = _appendix_b()
    ctl = SpindleController(ControllerConfig(blind_nyquist_fraction=0.2), model)
    ctl.law.set_speed(rpm)
    assert ctl.law.harmonics == blind                      # 0.2 x Nyquist, at least 2
    ctl = SpindleController(ControllerConfig(blind_nyquist_fraction=0.2), model, zoh_inter_sample_model(model))
    ctl.law.set_speed(rpm)
    assert ctl.law.harmonics == full                       # with an inter-sample model: 0.95 x Nyquist
    ctl = SpindleController(ControllerConfig(), model)
    ctl.law.set_speed(rpm)
    assert ctl.law.harmonics == full                       # the default: the full band
