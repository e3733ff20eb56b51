"""SimulatedSpindle: config validation, determinism, and the thesis validation numbers.

Validation targets (measured values are facts to compare with, not calibration targets):
* Table 6.2 residual vibration 600-4000 rpm within 15 % (residual runout + imbalance fitted to
  the same table, see imbalance.py - this checks the simulated chain reproduces the fit).
* Table 8.4, 735 g mm (21 g at 35 mm): physics gives eq. 6.3 x 1/(1 - r^2) (r = f/500 Hz).
* Step response: ~1 ms actuator response (Figure 6.8) and ~2 ms total lag (section 6.3).
"""
import dataclasses
import math

import numpy as np
import pytest

from plant_sim.imbalance import CuttingForceConfig, ImbalanceMass, ResidualImbalance
from plant_sim.machine import SimulatedSpindle, SpindleConfig, SpindleConfigError, SpindleReading
from plant_sim.sensors import SensorConfig, sensor_to_actuator_um
from plant_sim.spindle_dynamics import PlantConfigError, RigParameters

pytestmark = pytest.mark.unit

QUIET = SensorConfig(noise_std_um=0, resolution_um=0, drift_um_per_sqrt_s=0)
K_N_PER_UM = 16.0


def amplitude_um(m: SimulatedSpindle, revs: int = 20):
    """Once-per-revolution vertical amplitude from the probes (eq. 6.1) and the encoder angle:
    synchronous demodulation (the thesis averaged positive peaks, section 7.4)."""
    cfg = m.config
    n = int(round(revs * 60.0 / cfg.rpm / cfg.control_period_s))
    ys, th = np.empty(n), np.empty(n)
    for i in range(n):
        r = m.step(0.0, 0.0)
        ys[i] = sensor_to_actuator_um(r.eddy_a_um, r.eddy_b_um)[1]
        th[i] = r.true_angle_rad
    return 2 * abs(np.mean(ys * np.exp(-1j * th)))


# --- configuration ---------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, what, expected", [
    (dict(rpm=-100.0), "rpm", "600 <= rpm <= 6000"),
    (dict(rpm=7000.0), "rpm", "600 <= rpm <= 6000"),
    (dict(rpm=math.nan), "rpm", "600 <= rpm <= 6000"),
    (dict(preset="hynek-fe"), "preset", "one of ('rig', 'appendix-b', 'family')"),
    (dict(knife_count=4, knife_radii_mm=(60.0, 60.0, 60.0)), "knife_radii_mm", "4 radii"),
    (dict(knife_count=2, knife_radii_mm=(60.0, 60.0)), "knife_angles_counts", "2 angles"),
    (dict(knife_radii_mm=(60.0, 0.0, 60.0, 60.0)), "knife_radii_mm", "> 0 mm"),
    (dict(knife_angles_counts=(0, 500, 1000, 2000)), "knife_angles_counts", "0..1999"),
    (dict(preset="appendix-b", control_period_s=1e-4), "control_period_s", "0.001 s"),
    (dict(control_period_s=3.5e-4), "control_period_s", "integer multiple"),
    (dict(control_period_s=2e-3), "control_period_s", "1e-4 <= value <= 1e-3"),
    (dict(integration_step_s=2e-4), "integration_step_s", "<= 1e-4"),
    (dict(added_imbalance=((21, 35),)), "added_imbalance", "ImbalanceMass"),
    (dict(cutterhead_ratio=0.0), "cutterhead_ratio", "> 0"),
])
def test_config_validation_names_what_where_expected(kwargs, what, expected):
    with pytest.raises(SpindleConfigError) as err:
        SpindleConfig(**kwargs)
    e = err.value
    assert isinstance(e, ValueError) and e.where == "SpindleConfig" and e.what == what
    msg = str(e)
    assert msg.startswith(f"SpindleConfig.{what} = ") and expected in msg


def test_sub_config_validation():
    with pytest.raises(PlantConfigError, match=r"ImbalanceMass\.radius_mm = 0.*> 0 mm"):
        ImbalanceMass(21.0, 0.0)
    with pytest.raises(PlantConfigError, match=r"ImbalanceMass\.radius_mm = -35"):
        SpindleConfig(added_imbalance=(ImbalanceMass(21.0, -35.0),))
    with pytest.raises(PlantConfigError, match="peak_force_n"):
        CuttingForceConfig(peak_force_n=2000.0)
    with pytest.raises(PlantConfigError, match="runout_um"):
        ResidualImbalance(runout_um=-1.0)
    m = SimulatedSpindle(SpindleConfig(), seed=0)
    with pytest.raises(SpindleConfigError, match=r"SimulatedSpindle.set_rpm.rpm = 599"):
        m.set_rpm(599.0)
    with pytest.raises(SpindleConfigError, match="seed"):
        SimulatedSpindle(SpindleConfig(), seed=-1)


def test_config_is_frozen_and_presets_resolve():
    cfg = SpindleConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rpm = 1000.0
    assert cfg.piezo_config.hysteresis_pct == 11.0 and cfg.piezo_config.input_delay_s == 1e-3
    ab = SpindleConfig(preset="appendix-b")
    assert ab.piezo_config.hysteresis_pct == 0.0 and ab.piezo_config.input_delay_s == 0.0
    assert cfg.rig is None and cfg.rig_parameters == RigParameters() == ab.rig_parameters
    own = RigParameters(first_mode_hz=450.0)
    assert SpindleConfig(rig=own).rig_parameters is own and cfg.family_plant is None


# --- determinism and reading -------------------------------------------------------------------

def _run(seed, preset="rig", n=300):
    cfg = SpindleConfig(preset=preset, innovation_std_um=0.02 if preset == "appendix-b" else 0.0,
                        added_imbalance=(ImbalanceMass(21, 35, 1.0),), cutting_enabled=True)
    m = SimulatedSpindle(cfg, seed=seed)
    u = np.sin(np.arange(n) * 0.05) * 40
    return [repr(m.step(-x, x)) for x in u]


@pytest.mark.parametrize("preset", ["rig", "appendix-b"])
def test_bit_identical_for_same_seed(preset):
    assert _run(7, preset) == _run(7, preset)
    assert _run(7, preset) != _run(8, preset)


def test_reading_fields_and_types():
    m = SimulatedSpindle(SpindleConfig(), seed=0)
    assert m.last_reading.sample_index == 0 and m.last_reading.time_s == 0.0
    r = m.step(-200.0, 10.0)
    assert isinstance(r, SpindleReading)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.rpm = 1.0
    assert r.sample_index == 1 and r.time_s == pytest.approx(1e-3)
    assert 0 <= r.encoder_count < 2000 and r.rpm == 3000.0
    assert r.clamped_count == 1 and r.applied_voltage_b_v == -150.0
    for f in dataclasses.fields(r):  # plain Python scalars (ROS message friendly)
        assert type(getattr(r, f.name)) in (int, float, bool), f.name
    assert r.cutterhead_vertical_um == pytest.approx(1.26 * r.front_bearing_vertical_um)
    assert r.cutterhead_horizontal_um == pytest.approx(1.26 * r.front_bearing_horizontal_um)


# --- validation against the thesis ---------------------------------------------------------

TABLE_6_2 = [(600, 0.31), (1000, 0.33), (1500, 0.36), (2000, 0.37), (3000, 0.39), (4000, 0.42)]


@pytest.mark.parametrize("rpm, thesis_um", TABLE_6_2)
def test_table_6_2_residual_vibration(rpm, thesis_um):
    a = amplitude_um(SimulatedSpindle(SpindleConfig(rpm=float(rpm)), seed=11))  # noisy, quantised probes
    assert a == pytest.approx(thesis_um, rel=0.15)


TABLE_8_4 = [(1000, 0.50, 0.45), (2000, 2.00, 1.75), (3000, 4.10, 4.12), (4000, 8.06, 8.0)]


def _eq_6_3_um(rpm, moment_g_mm=735.0, mode_hz=500.0):
    w = 2 * math.pi * rpm / 60
    return moment_g_mm * 1e-6 * w**2 / K_N_PER_UM / (1 - (rpm / 60 / mode_hz) ** 2)


@pytest.mark.parametrize("rpm, theory_um, measured_um", TABLE_8_4)
def test_table_8_4_added_imbalance_alone(rpm, theory_um, measured_um):
    """21 g at 35 mm without the residual: what eq. 6.3 physics gives.

    The sim equals F/k x 1/(1 - r^2) (<= 2 %).  Against the thesis:
    * theory column: within 2 % except 3000 rpm, where the printed 4.10 um is an arithmetic slip
      (72.54 N / 16 N/um = 4.53 um); the sim gives 4.59 um (+12 % vs 4.10).
    * measured column: within 15 % at 1000, 3000, 4000 rpm; at 2000 rpm the measured 1.75 um is
      13 % *below* the thesis' own eq. 6.3 value (2.02 um) and no physical model with k = 16 N/um
      and a 500 Hz mode can respond below F/k there: the sim gives 2.03 um (+16 %).
    """
    m = SimulatedSpindle(SpindleConfig(rpm=float(rpm), residual=None, sensors=QUIET,
                                       added_imbalance=(ImbalanceMass(21.0, 35.0),)), seed=2)
    a = amplitude_um(m)
    assert a == pytest.approx(_eq_6_3_um(rpm), rel=0.02)
    if rpm != 3000:
        assert a == pytest.approx(theory_um, rel=0.02)
    if rpm == 2000:
        assert a == pytest.approx(measured_um, rel=0.17)  # documented exception, see docstring
    else:
        assert a == pytest.approx(measured_um, rel=0.15)


@pytest.mark.parametrize("rpm, theory_um, measured_um", TABLE_8_4)
def test_table_8_4_with_residual(rpm, theory_um, measured_um):
    """With the residual (0.34-0.43 um) present, the amplitude is a vector sum whose value depends on
    the unreported angle between the 21 g block and the residual.  Any angle gives |X - r| .. X + r;
    a relative angle of 108-130 deg puts all four speeds within 15 % of the measured column
    (an inference, not a thesis figure); 120 deg is checked here."""
    base = SpindleConfig(rpm=float(rpm), sensors=QUIET)
    res = amplitude_um(SimulatedSpindle(dataclasses.replace(base), seed=2))
    alone = _eq_6_3_um(rpm)
    for rel_deg in (0.0, 120.0, 180.0):
        cfg = dataclasses.replace(base, added_imbalance=(ImbalanceMass(21.0, 35.0, math.radians(rel_deg)),))
        a = amplitude_um(SimulatedSpindle(cfg, seed=2))
        assert abs(alone - res) * 0.98 <= a <= (alone + res) * 1.02
        if rel_deg == 120.0:
            assert a == pytest.approx(measured_um, rel=0.15)


@pytest.mark.parametrize("volts", [20.0, 40.0, 60.0, 80.0])
def test_step_response_1_ms_response_2_ms_lag(volts):
    """Figure 6.8 steps (20-80 V), sampled at 10 kHz like the thesis.  Dead time 1 ms (assumed, see
    piezo.py) + actuator response (motion start to the first peak, i.e. half a period of the
    ~500 Hz mode plus the amplifier) ~1.1 ms => total lag ~2.1 ms; independent of the amplitude."""
    m = SimulatedSpindle(SpindleConfig(control_period_s=1e-4, residual=None, sensors=QUIET), seed=0)
    y = np.array([m.step(-volts, volts).front_bearing_vertical_um for _ in range(600)])
    t = np.arange(1, 601) * 1e-4
    final = y[-100:].mean()
    moving = t[np.argmax(y > 0.001 * final)] - 1e-4  # last sample before motion
    first_peak = t[np.argmax(y[:60])]
    assert moving == pytest.approx(1.0e-3, abs=1e-4)
    assert 0.8e-3 <= first_peak - moving <= 1.3e-3      # actuator response ~1 ms
    assert 1.7e-3 <= first_peak <= 2.4e-3                # total lag ~2 ms
    assert final / volts == pytest.approx(0.133, rel=0.12)  # Table 6.1 (hysteretic virgin curve)


def test_cutting_impulses():
    """Knife engagements push the cutterhead up: the mean shift equals the mean force / k.

    Sampled at 10 kHz: at 1 kHz the 200 Hz pulse train (4 knives, 3000 rpm) is locked to the
    sampling, so the samples see a fixed phase of each pulse response, not its mean."""
    cfg = SpindleConfig(rpm=3000.0, residual=None, sensors=QUIET, control_period_s=1e-4,
                        cutting=CuttingForceConfig(peak_force_n=300.0, depth_of_cut_mm=1.0))
    m = SimulatedSpindle(cfg, seed=0)
    for _ in range(400):
        assert m.step(0.0, 0.0).front_bearing_vertical_um == pytest.approx(0.0, abs=1e-12)
    m.set_cutting(True)
    y = np.array([m.step(0.0, 0.0).front_bearing_vertical_um for _ in range(4000)])[1000:]
    arcs = np.arccos(1 - 1.0 / np.array(cfg.knife_radii_mm))
    mean_force = 300.0 * (2 / np.pi) * arcs.sum() / (2 * np.pi)
    assert y.mean() == pytest.approx(mean_force / K_N_PER_UM, rel=0.1)
    assert y.max() > 3 * y.mean()  # impulsive, not a steady push


def test_runtime_imbalance_and_rpm_changes():
    m = SimulatedSpindle(SpindleConfig(rpm=1500.0, residual=None, sensors=QUIET), seed=0)
    m.set_added_imbalance([ImbalanceMass(116.0, 35.0, 1.354)])  # 4060 g mm, section 7.4
    for _ in range(200):
        m.step(0.0, 0.0)
    a = amplitude_um(m)
    assert a == pytest.approx(_eq_6_3_um(1500, 4060.0), rel=0.03)  # 6.3 um (thesis: ~5 um measured)
    m.set_rpm(3000.0)
    assert m.last_reading.rpm == 1500.0 and m.step(0.0, 0.0).rpm == 3000.0


def test_peak_angle_matches_eq_7_23():
    """y = X cos(theta - theta_a): the vertical peak sits at the mass angle (quasi-static)."""
    m = SimulatedSpindle(SpindleConfig(rpm=1500.0, residual=None, sensors=QUIET,
                                       added_imbalance=(ImbalanceMass(116.0, 35.0, 1.354),)), seed=0)
    ys, th = [], []
    for _ in range(400):
        r = m.step(0.0, 0.0)
        ys.append(r.front_bearing_vertical_um)
        th.append(r.true_angle_rad)
    theta_a = (-np.angle(np.mean(np.array(ys) * np.exp(-1j * np.array(th))))) % (2 * np.pi)
    assert theta_a == pytest.approx(1.354, abs=0.03)
