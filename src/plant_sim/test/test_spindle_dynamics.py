"""Plant presets: Appendix B exactly as printed, rig physics from chapter 6, exact sub-stepping, sweeps."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from planer_tools.thesis_reference import load_tables
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.sensors import SensorConfig, sensor_to_actuator_um
from plant_sim.appendix_b_dynamics import AppendixBDynamics
from plant_sim.rig_dynamics import RigDynamics
from plant_sim.spindle_dynamics import (APPENDIX_B_A, APPENDIX_B_B, APPENDIX_B_C, APPENDIX_B_F, PlantConfigError,
                                        RigParameters)

pytestmark = pytest.mark.unit


def test_appendix_b_matrices_exactly_as_printed():
    ab = load_tables()["appendix_b_model"]
    assert np.array_equal(APPENDIX_B_A, np.array(ab["A"]))
    assert np.array_equal(APPENDIX_B_B, np.array(ab["B"])[:, 0])
    assert np.array_equal(APPENDIX_B_C, np.array(ab["C"])[0])
    assert np.array_equal(APPENDIX_B_F, np.array(ab["F"])[:, 0])


def test_appendix_b_properties():
    dyn = AppendixBDynamics()
    assert dyn.dc_gain_um_per_v() == pytest.approx(0.0751, abs=1e-4)  # json note
    assert dyn.resonance_hz() == pytest.approx(354, abs=1.0)
    assert sorted(np.round(dyn.poles_hz())) == pytest.approx([270, 354, 354, 558], abs=1.0)
    assert abs(APPENDIX_B_C @ APPENDIX_B_B) < 1e-3  # C B ~ 0: response two samples late


def test_appendix_b_preset_is_the_bare_recursion():
    """Preset output == x(k+1) = A x + B u, y = C x for a random push-pull input (no extras)."""
    quiet = SensorConfig(noise_std_um=0, resolution_um=0, drift_um_per_sqrt_s=0)
    m = SimulatedSpindle(SpindleConfig(preset="appendix-b", residual=None, sensors=quiet), seed=0)
    u = np.random.default_rng(5).uniform(-100, 100, 300)
    x = np.zeros(4)
    for uk in u:
        r = m.step(-uk, uk)
        x = APPENDIX_B_A @ x + APPENDIX_B_B * uk
        assert r.front_bearing_vertical_um == pytest.approx(float(APPENDIX_B_C @ x), abs=1e-9)
        assert sensor_to_actuator_um(r.eddy_a_um, r.eddy_b_um)[1] == pytest.approx(float(APPENDIX_B_C @ x), abs=1e-9)


def test_rig_parameters_from_first_principles():
    p = RigParameters()
    assert p.stiffness_n_per_m == 16e6                                   # 14 + 2 N/um, section 6.2
    assert p.modal_mass_kg == pytest.approx(16e6 / (2 * math.pi * 500) ** 2)  # 1.621 kg
    assert p.modal_mass_kg == pytest.approx(1.621, abs=1e-3)
    dyn = RigDynamics(p, 1e-3, 1e-4, 1 / (2 * math.pi * 1424))
    assert abs(dyn.frequency_response_um_per_v(0.0)) == pytest.approx(0.133, rel=1e-9)  # Table 6.1
    with pytest.raises(PlantConfigError, match="damping_ratio"):
        RigParameters(damping_ratio=0.0)


def _substep_reference(dyn: RigDynamics, z0, d1, d2, switch, phasor, theta0, omega, n_fine=200):
    """Integrate the same ODE with a much finer ZOH grid (forces sampled at fine midpoints)."""
    a, bu, ef, n = dyn._a, dyn._bu, dyn._ef, dyn.n_states
    t, n_sub = dyn.control_period_s, dyn.force_substeps
    dt = t / (n_sub * n_fine)
    aug = np.zeros((n + 3, n + 3))
    aug[:n, :n], aug[:n, n:n + 1], aug[:n, n + 1:] = a * dt, bu * dt, ef * dt
    e = expm(aug)
    phi, gu, gf = e[:n, :n], e[:n, n], e[:n, n + 1:]
    z = np.array(z0, dtype=float)
    for i in range(n_sub * n_fine):
        u = d1 if i < switch * n_fine else d2
        th = theta0 + omega * (i + 0.5) * dt
        pe = phasor * complex(math.cos(th), math.sin(th))
        z = phi @ z + gu * u + gf @ np.array([pe.real, -pe.imag])
    return z


@pytest.mark.parametrize("switch", [0, 3])
def test_rig_period_matrices_equal_substep_integration(switch):
    """One precomputed period == stepping the 10 kHz sub-steps (drive switch + rotating force)."""
    dyn = RigDynamics(RigParameters(), 1e-3, 1e-4, 1 / (2 * math.pi * 1424), input_switch_substep=switch)
    omega, phasor, theta0 = 2 * math.pi * 100, 40.0 * complex(math.cos(0.3), -math.sin(0.3)), 1.1
    dyn.set_speed(omega)
    dyn.set_rotating_force(phasor)
    z0 = np.array([10.0, 1e-6, 1e-3, -2e-6, 4e-4])
    dyn._buf[:5] = z0
    dyn.step(20.0, -35.0, math.cos(theta0), math.sin(theta0))
    ref = _substep_reference(dyn, z0, 20.0, -35.0, switch, phasor, theta0, omega)
    assert np.allclose(dyn.state, ref, rtol=1e-6, atol=1e-12)


TWO_MODES = RigParameters(first_mode_hz=420.0, damping_ratio=0.12, static_gain_um_per_v=0.11,
                          second_mode_hz=1300.0, second_mode_damping=0.04, second_mode_share=0.15)


def test_no_second_mode_is_the_five_state_model():
    p = RigParameters(second_mode_hz=0.0)
    assert p == RigParameters() and not p.has_second_mode and len(p.modes()) == 1
    assert p.modes()[0] == (p.stiffness_n_per_m, p.modal_mass_kg, p.damping_n_s_per_m)
    dyn = RigDynamics(p, 1e-3, 1e-4, 1 / (2 * math.pi * 1424))
    assert dyn.n_states == 5 and dyn.state.shape == (5,)
    assert dyn._a.shape == (5, 5) and dyn._m.shape == (5, 9) and dyn._sub_m.shape == (10, 5, 9)
    assert dyn.mode_frequencies_hz() == (500.0,) and dyn.resonance_hz() == 500.0


def test_second_mode_shares_the_static_compliance():
    """k_i = k / share_i, m_i = k_i / w_i^2: sum 1/k_i = 1/k, so static gain and F/k are unchanged."""
    p = TWO_MODES
    (k1, m1, c1), (k2, m2, c2) = p.modes()
    k = p.stiffness_n_per_m
    assert 1 / k1 + 1 / k2 == pytest.approx(1 / k, rel=1e-12) and k / k2 == pytest.approx(0.15)
    assert math.sqrt(k1 / m1) / (2 * math.pi) == pytest.approx(420.0) and math.sqrt(k2 / m2) / (2 * math.pi) == \
        pytest.approx(1300.0)
    assert c2 / (2 * math.sqrt(k2 * m2)) == pytest.approx(0.04)
    dyn = RigDynamics(p, 1e-3, 1e-4, 2e-4)
    assert dyn.n_states == 9 and dyn.mode_frequencies_hz() == (420.0, 1300.0) and dyn.resonance_hz() == 420.0
    assert abs(dyn.frequency_response_um_per_v(0.0)) == pytest.approx(0.11, rel=1e-12) == dyn.dc_gain_um_per_v()
    force = np.full(dyn.force_substeps, 50.0)
    for _ in range(400):
        dyn.step(30.0, 30.0, 1.0, 0.0, force, 2 * force)
    assert dyn.vertical_um == pytest.approx(0.11 * 30.0 + 50.0 / 16.0, rel=1e-9)
    assert dyn.horizontal_um == pytest.approx(100.0 / 16.0, rel=1e-9)


@pytest.mark.parametrize("kwargs, what, expected", [
    (dict(second_mode_hz=400.0, second_mode_damping=0.05, second_mode_share=0.1), "second_mode_hz",
     "> first_mode_hz = 500 Hz"),
    (dict(second_mode_hz=math.inf), "second_mode_hz", "0 (no second mode) or a finite value"),
    (dict(second_mode_hz=1200.0, second_mode_share=0.1), "second_mode_damping", "0 < value < 1"),
    (dict(second_mode_hz=1200.0, second_mode_damping=0.05), "second_mode_share", "0 < value < 1"),
    (dict(second_mode_hz=1200.0, second_mode_damping=0.05, second_mode_share=1.0), "second_mode_share",
     "fraction of the static compliance"),
    (dict(second_mode_share=0.1), "second_mode_share", "0 when second_mode_hz = 0"),
    (dict(second_mode_damping=0.1), "second_mode_damping", "0 when second_mode_hz = 0"),
])
def test_second_mode_validation(kwargs, what, expected):
    with pytest.raises(PlantConfigError) as err:
        RigParameters(**kwargs)
    assert err.value.what == what and str(err.value).startswith(f"RigParameters.{what} = ")
    assert expected in str(err.value)


@pytest.mark.parametrize("switch", [0, 4])
def test_two_mode_period_and_sub_steps_equal_fine_integration(switch):
    dyn = RigDynamics(TWO_MODES, 1e-3, 1e-4, 2e-4, input_switch_substep=switch)
    omega, phasor, theta0 = 2 * math.pi * 70, 25.0 * complex(math.cos(1.2), -math.sin(1.2)), 0.4
    dyn.set_speed(omega)
    dyn.set_rotating_force(phasor)
    z0 = np.array([5.0, 1e-6, 1e-3, -2e-6, 4e-4, 3e-7, -2e-4, 1e-7, 1e-4])
    dyn._buf[:9] = z0
    sub = np.zeros((10, 2))
    dyn.step(20.0, -35.0, math.cos(theta0), math.sin(theta0), substeps_um=sub)
    ref = _substep_reference(dyn, z0, 20.0, -35.0, switch, phasor, theta0, omega)
    assert np.allclose(dyn.state, ref, rtol=1e-6, atol=1e-12)
    assert dyn.vertical_um == pytest.approx((ref[1] + ref[5]) * 1e6, rel=1e-6)
    assert dyn.horizontal_um == pytest.approx((ref[3] + ref[7]) * 1e6, rel=1e-6)
    assert sub[-1] == pytest.approx([dyn.vertical_um, dyn.horizontal_um], rel=1e-9)


def test_rig_settle_rotating_is_periodic():
    dyn = RigDynamics(RigParameters(), 1e-3, 1e-4, 1e-4)
    omega = 2 * math.pi * 50
    dyn.set_speed(omega)
    dyn.set_rotating_force(30.0)
    dyn.settle_rotating(1.0, 0.0)
    z0 = dyn.state
    for k in range(20):  # 20 ms = one revolution at 3000 rpm
        th = omega * k * 1e-3
        dyn.step(0.0, 0.0, math.cos(th), math.sin(th))
    assert np.allclose(dyn.state, z0, rtol=1e-9, atol=1e-15)


def _sweep_peak_hz(cfg, fs, f_end, dur_s=2.0, amp_v=25.0):
    """Thesis-style linear sine sweep (25 V, 0.5 kHz/s, section 6.5.3); FRF = |Y|/|U| via FFT."""
    m = SimulatedSpindle(cfg, seed=1)
    n = int(dur_s * fs)
    t = np.arange(n) / fs
    u = amp_v * np.sin(2 * np.pi * 0.5 * (f_end / dur_s) * t**2)
    y = np.empty(n)
    for i in range(n):
        r = m.step(-u[i], u[i])
        y[i] = sensor_to_actuator_um(r.eddy_a_um, r.eddy_b_um)[1]  # eq. 6.1, vertical
    f = np.fft.rfftfreq(n, 1 / fs)
    h = np.abs(np.fft.rfft(y)) / np.maximum(np.abs(np.fft.rfft(u)), 1e-9)
    h = np.convolve(h, np.ones(41) / 41, "same")  # 20 Hz smoothing
    sel = (f > 50) & (f < 0.95 * f_end)
    return f[sel][np.argmax(h[sel])], m.plant


def test_rig_sine_sweep_shows_first_mode_near_500_hz():
    peak_hz, plant = _sweep_peak_hz(SpindleConfig(control_period_s=1e-4, residual=None), 1e4, 1000.0)
    f = np.arange(100.0, 1000.0, 0.5)
    analytic = f[np.argmax(np.abs(plant.frequency_response_um_per_v(f)))]
    # damped peak: 500 Hz * sqrt(1 - 2 zeta^2) lowered by the 1424 Hz amplifier -> ~477 Hz
    assert 450 <= peak_hz <= 510
    assert peak_hz == pytest.approx(analytic, rel=0.03)


def test_appendix_b_sine_sweep_shows_identified_pole():
    peak_hz, plant = _sweep_peak_hz(SpindleConfig(preset="appendix-b", residual=None), 1e3, 500.0)
    f = np.arange(50.0, 499.0, 0.5)
    analytic = f[np.argmax(np.abs(plant.frequency_response_um_per_v(f)))]
    assert peak_hz == pytest.approx(analytic, rel=0.03)
    assert peak_hz == pytest.approx(plant.resonance_hz(), rel=0.05)  # 354 Hz pole pair
