"""Plant presets: Appendix B exactly as printed, rig physics from chapter 6, exact sub-stepping, sweeps."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from planer_tools.thesis_reference import load_tables
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.sensors import SensorConfig, sensor_to_actuator_um
from plant_sim.spindle_dynamics import (APPENDIX_B_A, APPENDIX_B_B, APPENDIX_B_C, APPENDIX_B_F,
                                        AppendixBDynamics, PlantConfigError, RigDynamics, RigParameters)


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
    a, bu, ef = dyn._a, dyn._bu, dyn._ef
    t, n_sub = dyn.control_period_s, dyn.force_substeps
    dt = t / (n_sub * n_fine)
    aug = np.zeros((8, 8))
    aug[:5, :5], aug[:5, 5:6], aug[:5, 6:8] = a * dt, bu * dt, ef * dt
    e = expm(aug)
    phi, gu, gf = e[:5, :5], e[:5, 5], e[:5, 6:8]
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
