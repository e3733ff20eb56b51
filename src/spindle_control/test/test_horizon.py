"""The command horizon against a step-by-step simulation of the compensator without measurements,
and the controller's use of the voltages the driver reports it applied."""
import copy
import math

import numpy as np
import pytest

from planer_tools import thesis_reference
from spindle_control.controller import ControllerConfig, Mode, Sample, SpindleController
from spindle_control.horizon import HorizonPredictor, InnovationModel
from spindle_control.plant_model import StateSpaceModel
from spindle_control.reference import RunoutReference
from spindle_control.sweep import SweepConfig

pytestmark = pytest.mark.unit

TWO_PI = 2 * math.pi


def appendix_b_model():
    """The thesis' identified Appendix B model: a published plant model the tests know."""
    t = thesis_reference.table("appendix_b_model")
    return StateSpaceModel(t["A"], t["B"], t["C"], t["F"], t["Ts_s"], source="Appendix B")


def _samples(rpm, n, start=0, rng=None):
    """Encoder-synchronised samples of a spindle turning at ``rpm`` with a 2 um once-per-rev run-out."""
    rng = rng or np.random.default_rng(1)
    counts_per_ms = 2000 * rpm / 60.0 * 1e-3
    for k in range(start, start + n):
        cnt = int(k * counts_per_ms) % 2000
        th = (cnt + 0.5) * TWO_PI / 2000
        y = 2.0 * math.cos(th - 0.4) + 0.05 * rng.standard_normal()
        # probes at 45 deg: a = b = y / sqrt(2) gives y = sin(phi) a + cos(phi) b
        yield Sample(k, cnt, True, y / math.sqrt(2), y / math.sqrt(2), rpm, k * 1e-3)


def _tracking_controller(**cfg):
    ctl = SpindleController(ControllerConfig(**cfg), appendix_b_model())
    ctl.prepare_speed(3000.0)
    ctl.set_reference(RunoutReference(runout_um=(0.0, 6.0, 8.0, 5.0), knife_position_counts=(60, 560, 1060, 1560)))
    for s in _samples(3000.0, 600):
        ctl.update(s)
    assert ctl.mode is Mode.TRACKING
    return ctl


def _step_by_step(ctl, h):
    """The law run forward h samples on a copy, no output limits, measuring what it expects: its
    estimator's output plus the innovation model at that angle; learning and innovation model held."""
    law = copy.deepcopy(ctl.law)
    law.learning.set_gain(0.0)
    law.learning.leak = 0.0
    nu = law.innovation
    law.innovation = None
    theta = law._theta
    dtheta = law.speed.omega_rad_s * ctl.config.control_period_s
    prof = ctl.schedule.profile
    out = []
    for j in range(1, h + 1):
        y = law.comp.predicted_output_um() + nu.value_um(theta + j * dtheta)
        u, _ = law.step(y, theta + j * dtheta, prof, lambda v: (v, False))
        out.append(u)
    return np.array(out)


@pytest.mark.parametrize("cfg", [
    {},                                                     # learning (default)
    {"learning": False},                                    # reference advanced on the K_r path
    {"learning": False, "feedforward": True},               # thesis feedforward ahead too
    {"current_estimator": False, "horizon_samples": 80},    # predictor form, longer horizon
])
def test_horizon_equals_step_by_step_simulation(cfg):
    ctl = _tracking_controller(**cfg)
    if cfg.get("feedforward"):
        ctl.set_vibration_feedforward(2.0, 0.4)
    cmd = None
    for s in _samples(3000.0, 3, start=600):
        cmd = ctl.update(s)
    h = ctl.config.horizon_samples
    assert cmd.horizon_u_v is not None and cmd.horizon_u_v.shape == (h,)
    expected = np.clip(_step_by_step(ctl, h), -150, 150)
    np.testing.assert_allclose(cmd.horizon_u_v, expected, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(expected)) > 0.1          # a horizon that says something


@pytest.mark.parametrize("form", ["current", "predictor"])
def test_predictor_closed_form_is_the_recursion(form):
    rng = np.random.default_rng(4)
    a = 0.5 * rng.standard_normal((4, 4))
    b, c, kx, gain = (rng.standard_normal(4) for _ in range(4))
    ki = -0.3
    current = form == "current"
    hp = HorizonPredictor(a, b, c, kx, 15, ki=ki, m_gain=gain if current else None,
                          l_gain=None if current else gain)
    x1, i1 = rng.standard_normal(4), 0.7
    w, v, r = (rng.standard_normal(15) for _ in range(3))
    x, i, u = x1.copy(), i1, []
    for j in range(15):                   # eq. 7.22b, 7.19, 7.8 with y = C x + v
        xf = x + gain * v[j] if current else x
        u.append(-kx @ xf - ki * i + w[j])
        y = c @ x + v[j]
        x = a @ xf + b * u[-1] + (0.0 if current else gain * v[j])
        i += r[j] - y
    np.testing.assert_allclose(hp.predict(x1, i1, w, v, r), u, rtol=1e-10, atol=1e-10)
    with pytest.raises(ValueError, match="samples"):
        HorizonPredictor(a, b, c, kx, 0)


def test_the_periodic_fast_path_is_the_general_prediction():
    rng = np.random.default_rng(5)
    a = 0.5 * rng.standard_normal((4, 4))
    b, c, kx, m = (rng.standard_normal(4) for _ in range(4))
    hp = HorizonPredictor(a, b, c, kx, 30, ki=-0.2, m_gain=m)
    hp.set_speed(0.31, 4)
    x1 = rng.standard_normal(4)
    lr, li, nr, ni = (rng.standard_normal(4) for _ in range(4))
    d = complex(0.4, -1.1)
    w = 2.0 + hp.periodic_v(lr, li) - hp.first_harmonic_v(d)
    v = -0.3 + hp.periodic_v(nr, ni)
    np.testing.assert_allclose(hp.predict_periodic(x1, 0.5, (lr, li), (nr, ni), 2.0, -0.3, 1.5, d),
                               hp.predict(x1, 0.5, w, v, 1.5), rtol=1e-10, atol=1e-10)


def test_innovation_model_learns_a_periodic_innovation():
    nu = InnovationModel(3, 200.0)
    th = np.arange(4000) * TWO_PI / 20 + 0.01
    for t in th:
        nu.update(t, 0.3 + 1.5 * math.cos(t - 0.4) - 0.5 * math.sin(2 * t))
    for t in (0.2, 1.7, 4.0):
        assert nu.value_um(t) == pytest.approx(0.3 + 1.5 * math.cos(t - 0.4) - 0.5 * math.sin(2 * t), abs=0.05)


def test_horizon_zero_means_no_horizon_and_bit_identical_answers():
    with_h = _tracking_controller()
    without = _tracking_controller(horizon_samples=0)
    for s in _samples(3000.0, 50, start=600):
        a, b = with_h.update(s), without.update(s)
        assert (a.voltage_b_v, a.voltage_d_v) == (b.voltage_b_v, b.voltage_d_v)
        assert b.horizon_u_v is None and a.horizon_u_v is not None


def test_catch_up_update_has_no_horizon_but_the_same_state():
    a, b = _tracking_controller(), _tracking_controller()
    for s in _samples(3000.0, 20, start=600):
        ca, cb = a.update(s), b.update(s, answer=False)
        assert cb.horizon_u_v is None
        assert ca.voltage_d_v == cb.voltage_d_v


def test_applied_voltage_replaces_the_meant_one_in_the_estimator():
    meant = _tracking_controller()
    told = copy.deepcopy(meant)
    xe = told.law.comp._xe.copy()
    # the driver reports 5 V more than was commanded over the period the next sample closes
    told._take_applied(told._last_u + 5.0)
    np.testing.assert_allclose(told.law.comp._xe - xe, told.law.comp._b * 5.0)
    assert told.limiter.u_prev == pytest.approx(meant._last_u + 5.0)
    # through update: the report changes the answer; reporting what was commanded changes nothing
    s = next(_samples(3000.0, 1, start=600))
    told, same = copy.deepcopy(meant), copy.deepcopy(meant)
    fields = (s.sample_index, s.encoder_count, s.index_seen, s.eddy_a_um, s.eddy_b_um, s.speed_rpm, s.stamp_s)
    b = told.update(Sample(*fields, applied_u_v=meant._last_u + 5.0))
    c = same.update(Sample(*fields, applied_u_v=meant._last_u))
    a = meant.update(s)
    assert a.voltage_d_v != b.voltage_d_v
    assert a.voltage_d_v == c.voltage_d_v


def test_the_identification_horizon_is_the_sweep_and_the_record_takes_the_applied_voltage():
    ctl = SpindleController(ControllerConfig(horizon_samples=30))
    for s in _samples(600.0, 5):
        ctl.update(s)
    ctl.start_identification(SweepConfig())
    samples = list(_samples(600.0, 100, start=5))
    cmd = ctl.update(samples[0])
    sweep = ctl.sweep._sweep
    np.testing.assert_allclose(cmd.voltage_d_v, sweep[0])
    np.testing.assert_allclose(cmd.horizon_u_v, sweep[1:31])
    s = samples[1]
    ctl.update(Sample(s.sample_index, s.encoder_count, s.index_seen, s.eddy_a_um, s.eddy_b_um, s.speed_rpm,
                      s.stamp_s, applied_u_v=sweep[0] + 1.5))
    assert ctl.sweep._u[0] == pytest.approx(sweep[0] + 1.5)


def test_modes_without_control_predict_zero():
    ctl = SpindleController(ControllerConfig(horizon_samples=10))        # no model: idle, 0 V
    cmd = ctl.update(next(_samples(3000.0, 1)))
    assert cmd.voltage_d_v == 0.0 and np.all(cmd.horizon_u_v == 0.0) and cmd.horizon_u_v.size == 10


def test_with_a_horizon_the_input_counts_as_stopped_after_the_horizon():
    ctl = _tracking_controller(horizon_samples=50)
    t_last = 0.599
    assert not any(ctl.watchdog(t_last + 1e-3 * j) for j in range(1, 50))
    assert ctl.watchdog(t_last + 0.0505) and ctl.mode is Mode.FAULT


def test_a_late_watchdog_call_restarts_the_window_instead_of_tripping():
    ctl = _tracking_controller(horizon_samples=0)
    ctl.watchdog(0.600)
    assert not ctl.watchdog(0.601)
    # the process was stopped for 30 ms: the first call after it must not blame the input
    assert not ctl.watchdog(0.631)
    assert ctl.mode is Mode.TRACKING
    # the input really stopped: timely calls (every 1 ms) trip once the window has passed
    tripped = [ctl.watchdog(0.631 + 1e-3 * j) for j in range(1, 8)]
    assert tripped == [False] * 5 + [True] * 2
    assert ctl.status().watchdog_trips == 1
