"""Imbalance cancellation pieces (section 7.4 and the internal-model / learning term)."""
import math

import numpy as np
import pytest

from spindle_control.controller_config import ControllerConfig
from spindle_control.design import SpeedDesign, learning_spectral_radius
from spindle_control.disturbance import (HarmonicLearning, ImbalanceFeedforward, SynchronousEstimator,
                                         estimate_vibration, harmonic_count)
from spindle_control.lqg import design_lqg

from planer_tools import thesis_reference
from spindle_control.plant_model import StateSpaceModel

pytestmark = pytest.mark.unit


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


def test_estimate_vibration_eq_7_23():
    rng = np.random.default_rng(1)
    th = np.mod(np.arange(3000) * 0.13, 2 * math.pi)
    y = 5.0 * np.cos(th - 1.354) + 0.4 + rng.normal(0, 0.1, th.size)     # section 7.4: 5 um at 1.354 rad
    x, a, off = estimate_vibration(th, y)
    assert x == pytest.approx(5.0, abs=0.02) and a == pytest.approx(1.354, abs=0.01)
    assert off == pytest.approx(0.4, abs=0.01)
    with pytest.raises(ValueError):
        estimate_vibration([0.0, 1.0], [1.0, 2.0])


def test_feedforward_is_the_vibration_through_the_static_gain():
    ff = ImbalanceFeedforward(2.0, 0.5, 0.133)
    assert ff.disturbance_input_v(0.5, 100.0) == pytest.approx(2.0 / 0.133)          # eq. 7.24 at theta = theta_a
    adv = ImbalanceFeedforward(2.0, 0.5, 0.133, advance_s=0.002)
    assert adv.disturbance_input_v(0.5 - 100.0 * 0.002, 100.0) == pytest.approx(2.0 / 0.133)
    with pytest.raises(ValueError):
        ImbalanceFeedforward(math.nan, 0.0, 0.133)


def test_synchronous_estimator():
    est = SynchronousEstimator(1, 200)
    for k in range(2000):
        th = (k * 0.21) % (2 * math.pi)
        est.update1(th, 3.0 * math.cos(th - 2.0))
    assert est.amplitude() == pytest.approx(3.0, rel=0.02) and est.angle_rad() == pytest.approx(2.0, abs=0.02)


def test_harmonic_count_stays_below_nyquist():
    assert harmonic_count(5000, 1e-3, 60, 0.95) == 5       # 83.3 Hz x 5 = 417 Hz < 475 Hz
    assert harmonic_count(1000, 1e-3, 60, 0.95) == 28
    assert harmonic_count(1000, 1e-3, 10, 0.95) == 10


def test_learning_cancels_a_periodic_disturbance_on_the_model():
    m = appendix_b_model()
    g = design_lqg(m, alpha=1e3, rho=1e7)
    rpm = 3000.0
    sp = SpeedDesign(g, ControllerConfig(), rpm, 0.0)
    lr = HarmonicLearning(sp.closed_loop_response, sp.learning_step)
    from spindle_control.lqg import LqgCompensator
    comp = LqgCompensator(g)
    x = np.zeros(4)
    dth = 2 * math.pi * rpm / 60 * 1e-3
    err = []
    for k in range(4000):
        th = (k * dth) % (2 * math.pi)
        d = 40.0 * math.cos(th - 0.7) + 10.0 * math.cos(3 * th)      # input disturbance [V]: 1x and 3x
        y = float((m.c @ x)[0])
        u = comp.control_v(y, 0.0) + lr.output_v(th)
        comp.update(u, y, 0.0)
        lr.learn(-y)
        x = m.a @ x + m.b.ravel() * (u + d)
        err.append(y)
    err = np.array(err)
    assert np.max(np.abs(err[:200])) > 1.0
    assert np.max(np.abs(err[-500:])) < 0.01 * np.max(np.abs(err[:200]))


def test_learning_loop_is_checked_for_stability():
    g = design_lqg(appendix_b_model(), alpha=1e3, rho=1e7)
    sp = SpeedDesign(g, ControllerConfig(), 1000.0, 0.0)
    assert sp.learning_stable
    assert learning_spectral_radius(g, 2 * math.pi * 1000 / 60e3, sp.closed_loop_response, sp.learning_step) < 1
    # a far too large step is unstable - and the design halves it until it is not
    assert learning_spectral_radius(g, 2 * math.pi * 1000 / 60e3, sp.closed_loop_response, 0.5) > 1
