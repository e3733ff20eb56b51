"""LQG tracking with integral action (section 7.3): Riccati designs, checks, compensator."""
import math

import control
import numpy as np
import pytest

from spindle_control.plant_model import StateSpaceModel
from spindle_control.lqg import (LqgCompensator, LqgDesignError, NotControllableError, NotObservableError,
                                 closed_loop_matrices, design_lqg)

from planer_tools import thesis_reference

pytestmark = pytest.mark.unit


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


def test_design_matches_python_control_riccati():
    m = appendix_b_model()
    g = design_lqg(m, alpha=10.0, beta=2.0, rho=1e5, gamma=3.0)
    n = m.order
    a_aug = np.block([[m.a, np.zeros((n, 1))], [-m.c, np.ones((1, 1))]])
    b_aug = np.vstack([m.b, [[0.0]]])
    k, _, _ = control.dlqr(a_aug, b_aug, 10.0 * np.eye(n + 1), 2.0 * np.eye(1))   # eq. 7.12-7.15, Q = alpha I
    assert np.allclose(np.r_[g.kx, g.ki], np.asarray(k).ravel())
    v = 1e5 * float((m.f.T @ m.f)[0, 0])            # V = rho F^T F, Z = gamma C C^T
    z = 3.0 * float((m.c @ m.c.T)[0, 0])
    l_gain, p, _ = control.dlqe(m.a, m.f, m.c, v * np.eye(1), z * np.eye(1))
    assert np.allclose(g.l_gain, np.asarray(l_gain).ravel(), rtol=1e-6)
    assert np.allclose(g.l_gain, m.a @ g.m_gain)     # predictor gain L = A M
    assert g.kr == pytest.approx(1.0 / m.dc_gain_um_per_v())
    assert np.max(np.abs(np.linalg.eigvals(closed_loop_matrices(g)[0]))) < 1.0


def test_uncontrollable_model_refused():
    a = np.diag([0.5, 0.3])
    b = np.array([1.0, 0.0])          # the second state cannot be moved
    c = np.array([1.0, 1.0])
    with pytest.raises(NotControllableError, match="not controllable: rank"):
        design_lqg(StateSpaceModel(a, b, c, b))


def test_unobservable_model_refused():
    a = np.diag([0.5, 0.3])
    b = np.array([1.0, 1.0])
    c = np.array([1.0, 0.0])          # the second state is invisible to the probes
    with pytest.raises(NotObservableError, match="not observable: rank"):
        design_lqg(StateSpaceModel(a, b, c, b))


def test_plant_zero_at_dc_blocks_integral_action():
    # y = (q^-1 - q^-2) u: zero at z = 1, integral action impossible (augmented pair uncontrollable)
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([1.0, 0.0])
    c = np.array([1.0, -1.0])
    with pytest.raises(NotControllableError, match="integral-augmented"):
        design_lqg(StateSpaceModel(a, b, c, b))


@pytest.mark.parametrize("kwargs", [dict(alpha=0.0), dict(beta=-1.0), dict(rho=math.nan), dict(kr=math.inf)])
def test_bad_tuning_refused(kwargs):
    with pytest.raises(LqgDesignError):
        design_lqg(appendix_b_model(), **kwargs)


def _step(g, m, n=300, r=1.0):
    comp = LqgCompensator(g)
    x = np.zeros(m.order)
    ys = []
    for _ in range(n):
        y = float((m.c @ x)[0])
        ys.append(y)
        x = m.a @ x + m.b.ravel() * comp.step(y, r)
    return np.array(ys)


def test_integral_action_removes_the_steady_state_error():
    m = appendix_b_model()
    with_i = _step(design_lqg(m, alpha=1e3, rho=1e7), m)
    without = _step(design_lqg(m, alpha=1e3, rho=1e7, integral=False), m)   # Figure 7.8: K_i = 0, same K_x
    assert abs(with_i[-1] - 1.0) < 1e-3
    assert abs(without[-1] - 1.0) > 0.05


def test_compensator_equals_the_closed_loop_matrices():
    m = appendix_b_model()
    for current in (True, False):
        g = design_lqg(m, alpha=100.0, rho=1e5, current_estimator=current)
        big_a, b_r, _, c_cl, _ = closed_loop_matrices(g)
        xs = np.zeros(big_a.shape[0])
        ref = []
        for _ in range(80):
            ref.append(float((c_cl @ xs)[0]))
            xs = big_a @ xs + b_r[:, 0]
        assert np.allclose(_step(g, m, 80), ref, atol=1e-9)


def test_dropout_is_prediction_only():
    m = appendix_b_model()
    comp = LqgCompensator(design_lqg(m))
    u0 = comp.control_v(math.nan, 0.0)
    assert math.isfinite(u0)
    comp.update(u0, math.nan, 0.0)
    assert comp.integral_um == 0.0
