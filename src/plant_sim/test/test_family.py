"""Preset ``family``: the draw (deterministic, in range), and that the machine built from it has the
drawn static gain, modes and dead time; refusals of what the family draws itself."""
import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import find_peaks

from plant_sim.family import DEAD_TIME_STEP_S, FAMILY_RANGES, FamilyPlant, draw_family_plant
from plant_sim.machine import PRESETS, SimulatedSpindle, SpindleConfig, SpindleConfigError
from plant_sim.piezo import PiezoConfig, PrandtlIshlinskii
from plant_sim.rig_dynamics import RigDynamics
from plant_sim.sensors import SensorConfig
from plant_sim.spindle_dynamics import PlantConfigError, RigParameters

pytestmark = pytest.mark.unit

QUIET = SensorConfig(noise_std_um=0, resolution_um=0, drift_um_per_sqrt_s=0)
SEEDS = range(201)


def _family(plant_seed, **kw):
    return SpindleConfig(preset="family", plant_seed=plant_seed, residual=None, sensors=QUIET, **kw)


# --- the draw ----------------------------------------------------------------------------------

def test_draw_is_deterministic_inside_every_range_and_seeds_differ():
    draws = [draw_family_plant(s) for s in SEEDS]
    assert draws == [draw_family_plant(s) for s in SEEDS]
    assert len({dataclasses.astuple(d)[1:] for d in draws}) == len(draws)
    for name, (lo, hi) in FAMILY_RANGES.items():
        values = np.array([getattr(d, name) for d in draws])
        assert np.all((lo <= values) & (values <= hi)), name
        assert values.max() - values.min() > 0.5 * (hi - lo), name      # spread over the range, not stuck
    dead = np.array([d.dead_time_s for d in draws])
    steps = dead / DEAD_TIME_STEP_S
    assert np.allclose(steps, np.round(steps), rtol=0, atol=1e-9)        # whole 0.1 ms steps
    assert set(np.round(steps).astype(int)) == set(range(4, 15))         # all of 0.4 .. 1.4 ms occur
    assert all(isinstance(d.plant_seed, int) for d in draws)


def test_draw_gives_the_machine_parameters():
    d = draw_family_plant(7)
    rig, pz = d.rig_parameters(), d.piezo_config()
    assert isinstance(rig, RigParameters) and isinstance(pz, PiezoConfig)
    assert rig.stiffness_n_per_m == RigParameters().stiffness_n_per_m                # 16 N/um, as the rig
    assert (rig.first_mode_hz, rig.damping_ratio, rig.static_gain_um_per_v) == \
        (d.first_mode_hz, d.first_mode_damping, d.static_gain_um_per_v)
    assert (rig.second_mode_hz, rig.second_mode_damping, rig.second_mode_share) == \
        (d.second_mode_hz, d.second_mode_damping, d.second_mode_share)
    assert pz.input_delay_s == d.dead_time_s and pz.hysteresis_pct == d.hysteresis_pct
    assert pz.amplifier_time_constant_s == pytest.approx(d.amplifier_time_constant_s, rel=1e-12)
    assert pz.voltage_limit_v == PiezoConfig().voltage_limit_v
    out = d.to_dict()
    assert out["plant_seed"] == 7 and type(out["plant_seed"]) is int
    assert all(type(v) is float for k, v in out.items() if k != "plant_seed")
    assert out["amplifier_bandwidth_hz"] == pytest.approx(1 / (2 * math.pi * d.amplifier_time_constant_s))
    assert out["stiffness_n_per_um"] == 16.0 and out["dead_time_s"] == d.dead_time_s


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3", None])
def test_bad_plant_seed_is_refused_naming_it(bad):
    with pytest.raises(PlantConfigError) as err:
        draw_family_plant(bad)
    assert err.value.what == "plant_seed" and "an integer >= 0" in str(err.value)
    with pytest.raises(SpindleConfigError, match=r"SpindleConfig\.plant_seed = .*an integer >= 0"):
        SpindleConfig(preset="family", plant_seed=bad)
    with pytest.raises(SpindleConfigError, match="plant_seed"):          # validated for every preset
        SpindleConfig(plant_seed=bad)


def test_a_family_plant_outside_the_family_is_refused():
    d = draw_family_plant(3)
    with pytest.raises(PlantConfigError, match=r"FamilyPlant\.first_mode_hz = 700.*350 <= value <= 650"):
        dataclasses.replace(d, first_mode_hz=700.0)
    with pytest.raises(PlantConfigError, match=r"FamilyPlant\.dead_time_s = 0\.00075.*multiple of 0\.0001"):
        dataclasses.replace(d, dead_time_s=0.75e-3)


@pytest.mark.parametrize("field, value", [("rig", RigParameters()), ("piezo", PiezoConfig())])
def test_family_refuses_rig_or_piezo_given_by_hand(field, value):
    with pytest.raises(SpindleConfigError) as err:
        SpindleConfig(preset="family", plant_seed=4, **{field: value})
    e = err.value
    assert e.what == field and "None with preset 'family'" in str(e) and "plant_seed = 4" in str(e)


# --- the machine of a draw ---------------------------------------------------------------------

def test_family_preset_is_the_draws_machine():
    assert "family" in PRESETS
    cfg = _family(12)
    d = draw_family_plant(12)
    m = SimulatedSpindle(cfg, seed=5)
    assert cfg.family_plant == d and m.family_plant == d
    assert cfg.rig_parameters == d.rig_parameters() and cfg.piezo_config == d.piezo_config()
    assert isinstance(m.plant, RigDynamics) and m.plant.n_states == 9 and m.truth_substeps == 10
    assert m.plant.integration_step_s == 1e-4
    assert m.piezo.hysteresis.hysteresis_pct_measured() == pytest.approx(d.hysteresis_pct, abs=0.3)
    assert SimulatedSpindle(SpindleConfig(), seed=5).family_plant is None
    with pytest.raises(AttributeError):
        m.family_plant = d


def test_power_up_angle_is_the_draws_and_seed_drives_only_the_noise():
    def run(plant_seed, seed):
        m = SimulatedSpindle(SpindleConfig(preset="family", plant_seed=plant_seed), seed=seed)
        first = m.last_reading
        return first.true_angle_rad, [m.step(-10.0, 10.0).eddy_a_um for _ in range(200)]
    angle, a = run(9, 0)
    assert angle == draw_family_plant(9).power_up_angle_rad
    angle_other_noise, b = run(9, 1)
    assert angle_other_noise == angle and a != b                          # the noise seed changes the noise
    assert run(9, 0) == (angle, a)                                        # bit-identical for the same seeds
    assert run(10, 0)[0] == draw_family_plant(10).power_up_angle_rad != angle


@pytest.mark.parametrize("plant_seed", [0, 57, 133])
def test_static_gain_and_static_force_response_are_the_draws(plant_seed):
    """Push-pull step of V: the final front-bearing displacement is G (H(V_D) - H(V_B)) / 2 with the
    draw's gain G and the hysteresis operator's virgin output H; a static force gives F / k."""
    d = draw_family_plant(plant_seed)
    m = SimulatedSpindle(_family(plant_seed), seed=0)
    volts = 60.0
    for _ in range(300):
        r = m.step(-volts, volts)
    hb, hd = PrandtlIshlinskii(d.hysteresis_pct, 150.0, 8).apply((-volts, volts))
    assert r.front_bearing_vertical_um == pytest.approx(d.static_gain_um_per_v * 0.5 * (hd - hb), rel=1e-6)
    dyn = RigDynamics(d.rig_parameters(), 1e-3, 1e-4, d.amplifier_time_constant_s)
    force = np.full(dyn.force_substeps, 80.0)
    for _ in range(300):
        dyn.step(0.0, 0.0, 1.0, 0.0, force, -force)
    assert dyn.vertical_um == pytest.approx(80.0 / 16.0, rel=1e-6)     # F / k, k = 16 N/um
    assert dyn.horizontal_um == pytest.approx(-80.0 / 16.0, rel=1e-6)


def _modal_frf_um_per_v(d: FamilyPlant, f_hz):
    """Textbook modal superposition of the draw: G / (1 + s tau) sum_i share_i / (1 - r_i^2 + 2 j z_i r_i)."""
    def mode(share, fn, z):
        r = f_hz / fn
        return share / (1 - r**2 + 2j * z * r)
    s2 = d.second_mode_share
    mech = mode(1 - s2, d.first_mode_hz, d.first_mode_damping) + mode(s2, d.second_mode_hz, d.second_mode_damping)
    return d.static_gain_um_per_v * mech / (1 + 2j * np.pi * f_hz * d.amplifier_time_constant_s)


def _peaks_hz(d: FamilyPlant, f_hz):
    """Local maxima of the draw's |FRF|, and the peak mode 1 alone would have (with the amplifier)."""
    h = np.abs(_modal_frf_um_per_v(d, f_hz))
    peaks = f_hz[1:-1][(h[1:-1] > h[:-2]) & (h[1:-1] > h[2:])]
    r, z = f_hz / d.first_mode_hz, d.first_mode_damping
    alone = np.abs(1 / (1 - r**2 + 2j * z * r) / (1 + 2j * np.pi * f_hz * d.amplifier_time_constant_s))
    return peaks, f_hz[np.argmax(alone)]


def test_every_draw_shows_both_modes_where_drawn():
    """Two resonance peaks for every seed: the second within 2.5 % of the drawn second mode, the first
    at most 10 % below where the drawn first mode alone (damped, behind the amplifier) would peak."""
    f = np.arange(100.0, 3000.0, 0.5)
    for seed in SEEDS:
        d = draw_family_plant(seed)
        peaks, first_alone = _peaks_hz(d, f)
        assert len(peaks) == 2, (seed, peaks)
        assert peaks[1] == pytest.approx(d.second_mode_hz, rel=0.025), seed
        assert 0.9 * first_alone <= peaks[0] <= first_alone + 0.5, seed


@pytest.mark.parametrize("plant_seed", [0, 4, 32])
def test_mode_frequencies_from_the_frequency_response_match_the_draw(plant_seed):
    """The plant's poles are the drawn modes; its FRF is the modal superposition of the draw; a
    thesis-style sine sweep (25 V, section 6.5.3) through the whole machine peaks where that FRF does."""
    d = draw_family_plant(plant_seed)
    cfg = _family(plant_seed, control_period_s=1e-4)
    m = SimulatedSpindle(cfg, seed=1)
    poles = np.linalg.eigvals(m.plant._a)
    poles = poles[poles.imag > 0]
    fn, zeta = np.abs(poles) / (2 * np.pi), -poles.real / np.abs(poles)
    order = np.argsort(fn)                 # each mode twice: vertical and horizontal axis
    assert fn[order] == pytest.approx(np.repeat([d.first_mode_hz, d.second_mode_hz], 2), rel=1e-9)
    assert zeta[order] == pytest.approx(np.repeat([d.first_mode_damping, d.second_mode_damping], 2), rel=1e-9)

    f = np.arange(50.0, 2600.0, 0.5)
    assert np.allclose(m.plant.frequency_response_um_per_v(f), _modal_frf_um_per_v(d, f), rtol=1e-9, atol=0)
    assert m.plant.frequency_response_um_per_v(0.0) == pytest.approx(d.static_gain_um_per_v, rel=1e-12)
    assert m.plant.dc_gain_um_per_v() == d.static_gain_um_per_v
    assert m.plant.mode_frequencies_hz() == (d.first_mode_hz, d.second_mode_hz)

    fs, dur_s, f_end = 1e4, 2.0, 2600.0
    n = int(dur_s * fs)
    t = np.arange(n) / fs
    u = 25.0 * np.sin(2 * np.pi * 0.5 * (f_end / dur_s) * t**2)
    y = np.array([m.step(-ui, ui).front_bearing_vertical_um for ui in u])
    fq = np.fft.rfftfreq(n, 1 / fs)
    h = np.abs(np.fft.rfft(y)) / np.maximum(np.abs(np.fft.rfft(u)), 1e-9)
    h = np.convolve(h, np.ones(41) / 41, "same")  # 20 Hz smoothing
    sel = (fq > 100.0) & (fq < 0.95 * f_end)
    found = fq[sel][find_peaks(h[sel], prominence=0.005 * h[sel].max())[0]]   # the next ones: < 0.1 %
    expected = _peaks_hz(d, f)[0]
    assert len(found) == 2
    assert found == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("plant_seed", [0, 1, 2, 11])
def test_dead_time_is_the_draws_at_the_sub_step_resolution(plant_seed):
    """From rest (no imbalance), the first sub-step that moves after a step command starts at the
    drawn dead time: 0 until then, exactly."""
    d = draw_family_plant(plant_seed)
    m = SimulatedSpindle(_family(plant_seed), seed=0)
    rows = np.zeros((m.truth_substeps, 2))
    y = []
    for _ in range(3):
        m.step(-40.0, 40.0, rows)
        y.extend(rows[:, 1])
    y = np.array(y)
    first = int(np.argmax(y != 0.0))       # row j is the end of sub-step j + 1, i.e. it moved from j h on
    assert y[first] > 0 and np.all(y[:first] == 0.0)
    assert first * 1e-4 == pytest.approx(d.dead_time_s, abs=1e-12)


def test_family_runs_imbalance_cutting_and_truth_as_the_rig():
    from plant_sim.imbalance import ImbalanceMass
    cfg = SpindleConfig(preset="family", plant_seed=21, added_imbalance=(ImbalanceMass(21, 35, 1.0),),
                        cutting_enabled=True)
    m = SimulatedSpindle(cfg, seed=3)
    truth, probes = np.zeros((10, 2)), np.zeros((10, 2))
    for k in range(400):
        r = m.step(-5.0, 5.0, truth, probes)
        assert truth[-1, 1] == pytest.approx(r.cutterhead_vertical_um, abs=1e-9)
        assert (probes[-1, 0], probes[-1, 1]) == (r.eddy_a_um, r.eddy_b_um)
    assert math.isfinite(r.eddy_a_um) and r.feed_position_mm >= 0
    with pytest.raises(SpindleConfigError, match=r"control_period_s .*integer multiple"):
        SpindleConfig(preset="family", control_period_s=3.5e-4)
