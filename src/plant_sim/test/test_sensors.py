"""Eddy-current probes (eq. 6.1, 0.1 um, noise, drift of section 8.4) and the 2000-count encoder."""
import math

import numpy as np
import pytest

from plant_sim.imbalance import ImbalanceMass
from plant_sim.machine import SimulatedSpindle, SpindleConfig, SpindleConfigError
from plant_sim.sensors import (EddyCurrentSensors, SensorConfig, SpindleEncoder, actuator_to_sensor_um,
                               sensor_to_actuator_um)

pytestmark = pytest.mark.unit

QUIET = SensorConfig(noise_std_um=0, resolution_um=0, drift_um_per_sqrt_s=0)


def test_eq_6_1_frame_rotation():
    r2 = math.sqrt(0.5)
    assert actuator_to_sensor_um(0.0, 1.0) == pytest.approx((r2, r2))     # pure vertical: both probes
    assert actuator_to_sensor_um(1.0, 0.0) == pytest.approx((r2, -r2))    # pure horizontal: opposite
    xs, ys = 0.7, -1.9
    xa, ya = sensor_to_actuator_um(xs, ys)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    assert (xa, ya) == pytest.approx((c * xs - s * ys, s * xs + c * ys))  # eq. 6.1 literally
    assert actuator_to_sensor_um(xa, ya) == pytest.approx((xs, ys))


def test_machine_probes_see_vertical_push_at_45_degrees():
    m = SimulatedSpindle(SpindleConfig(residual=None, sensors=QUIET), seed=0)
    for _ in range(50):
        r = m.step(-60.0, 60.0)
    v = r.front_bearing_vertical_um
    assert r.eddy_a_um == pytest.approx(v / math.sqrt(2)) and r.eddy_b_um == pytest.approx(v / math.sqrt(2))
    assert sensor_to_actuator_um(r.eddy_a_um, r.eddy_b_um)[1] == pytest.approx(v)


def test_quantisation_and_noise():
    cfg = SensorConfig(drift_um_per_sqrt_s=0.0)
    s = EddyCurrentSensors(cfg, 1e-3, np.random.default_rng(0))
    a = np.array([s.measure(0.0, 1.234)[0] for _ in range(20000)])
    assert np.allclose(a / 0.1, np.round(a / 0.1), atol=1e-9)  # multiples of 0.1 um
    true_a = 1.234 / math.sqrt(2)
    assert a.mean() == pytest.approx(true_a, abs=0.01)  # noise dithers the quantiser
    assert a.std() == pytest.approx(math.hypot(0.05, 0.1 / math.sqrt(12)), rel=0.1)


def test_drift_stays_within_2_um_per_minute_and_does_drift():
    cfg = SensorConfig(noise_std_um=0.0, resolution_um=0.0)
    finals, maxima = [], []
    for seed in range(40):
        s = EddyCurrentSensors(cfg, 1e-2, np.random.default_rng(seed))
        worst = 0.0
        for _ in range(6000):  # one minute at 100 Hz
            s.measure(0.0, 0.0)
            worst = max(worst, abs(s.drift_a_um), abs(s.drift_b_um))
        maxima.append(worst)
        finals.append(s.drift_a_um)
    assert max(maxima) <= 2.0
    assert 0.5 <= np.std(finals) <= 1.5   # ~1 um (1 sigma) after a minute: it does drift
    s.clear_offset()
    assert (s.drift_a_um, s.drift_b_um) == (0.0, 0.0)


def test_drift_bounded_over_ten_minutes_at_1_khz():
    s = EddyCurrentSensors(SensorConfig(noise_std_um=0.0, resolution_um=0.0), 1e-3, np.random.default_rng(3))
    worst = 0.0
    for _ in range(600_000):
        a, b = s.measure(0.0, 0.0)
        worst = max(worst, abs(a), abs(b))
    assert worst <= 2.0


def test_encoder_relative_until_index_then_absolute():
    enc = SpindleEncoder(2000, power_on_angle_rad=1.0)
    enc.update(0, 1.0)
    assert (enc.count, enc.index_seen, enc.revolution) == (0, False, 0) and math.isnan(enc.angle_rad)
    enc.update(0, 1.0 + 2 * math.pi * 100 / 2000 + 1e-9)
    assert enc.count == 100 and not enc.index_seen
    enc.update(1, 0.5)
    assert enc.index_seen and enc.revolution == 1
    assert enc.count == math.floor(0.5 * 2000 / (2 * math.pi))
    assert enc.angle_rad == pytest.approx(0.5, abs=2 * math.pi / 2000)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_machine_index_pulse_behaviour(seed):
    m = SimulatedSpindle(SpindleConfig(rpm=600.0, sensors=QUIET), seed=seed)
    r0 = m.last_reading
    assert r0.encoder_count == 0 and not r0.index_seen and math.isnan(r0.angle_rad)
    start_true = r0.true_angle_rad
    seen_at = None
    for k in range(1, 101):  # 600 rpm: 100 ms = exactly one revolution
        r = m.step(0.0, 0.0)
        if not r.index_seen:
            rel = (r.true_angle_rad - start_true) % (2 * math.pi)
            assert r.encoder_count == math.floor(rel * 2000 / (2 * math.pi)) % 2000
            assert math.isnan(r.angle_rad) and r.revolution == 0
        else:
            seen_at = seen_at or k
            assert r.encoder_count == math.floor(r.true_angle_rad * 2000 / (2 * math.pi)) % 2000
            assert abs(r.angle_rad - r.true_angle_rad) < 2 * math.pi / 2000 + 1e-12
    assert seen_at is not None  # within one revolution (section 7.5.3)
    assert r.revolution == 1


def test_power_on_offset_depends_on_seed():
    angles = {round(SimulatedSpindle(SpindleConfig(), seed=s).last_reading.true_angle_rad, 9) for s in range(5)}
    assert len(angles) == 5


def test_horizontal_imbalance_reaches_probes_with_opposite_sign():
    """A rotating force at the moment it is horizontal: probes a and b differ in sign (eq. 6.1)."""
    cfg = SpindleConfig(rpm=3000.0, residual=None, sensors=QUIET, added_imbalance=(ImbalanceMass(116, 35),))
    m = SimulatedSpindle(cfg, seed=0)
    for _ in range(200):
        r = m.step(0.0, 0.0)
        if abs(r.front_bearing_vertical_um) < 0.05 * abs(r.front_bearing_horizontal_um):
            assert r.eddy_a_um == pytest.approx(-r.eddy_b_um, abs=0.1 * abs(r.eddy_a_um))


# --- probe readings within the period (oversampling) -------------------------------------------

def test_measure_within_uses_the_periods_drift_and_the_same_noise():
    cfg = SensorConfig(resolution_um=0.0)
    s = EddyCurrentSensors(cfg, 1e-3, np.random.default_rng(4))
    out = np.zeros((9, 2))
    errors = []
    for _ in range(3000):
        s.measure(0.0, 1.0)
        drift = (s.drift_a_um, s.drift_b_um)
        s.measure_within(np.tile([0.0, 1.0], (9, 1)), out)
        assert (s.drift_a_um, s.drift_b_um) == drift            # no walk within the period
        errors.append(out - np.array(actuator_to_sensor_um(0.0, 1.0)) - drift)
    errors = np.concatenate(errors)
    assert np.abs(errors.mean(axis=0)).max() < 0.005
    assert errors.std(axis=0) == pytest.approx([0.05, 0.05], rel=0.05)
    assert abs(np.corrcoef(errors[:, 0], errors[:, 1])[0, 1]) < 0.05
    q = EddyCurrentSensors(SensorConfig(), 1e-3, np.random.default_rng(4))
    q.measure(0.3, 0.7)
    q.measure_within(np.full((5, 2), 0.5), out[:5])
    assert np.allclose(out[:5] / 0.1, np.round(out[:5] / 0.1), atol=1e-9)   # 0.1 um quantisation


def _probe_run(preset="rig", truth=False, probes=False, n=300, sensors=None, **kw):
    cfg = SpindleConfig(preset=preset, added_imbalance=(ImbalanceMass(21, 35, 1.0),),
                        cutting_enabled=preset != "appendix-b", sensors=sensors or SensorConfig(), **kw)
    m = SimulatedSpindle(cfg, seed=6)
    rows = m.truth_substeps
    t, p = (np.zeros((rows, 2)) if truth else None), (np.zeros((rows, 2)) if probes else None)
    readings, kept_t, kept_p = [], [], []
    for k in range(n):
        x = 40.0 * math.sin(0.05 * k)
        readings.append(m.step(-x, x, t, p))
        kept_t.append(None if t is None else t.copy())
        kept_p.append(None if p is None else p.copy())
    return m, readings, kept_t, kept_p


@pytest.mark.parametrize("preset, kw", [("rig", {}), ("family", {"plant_seed": 5}), ("appendix-b", {})])
def test_period_end_readings_are_bit_identical_with_or_without_probes(preset, kw):
    _, plain, _, _ = _probe_run(preset, **kw)
    _, with_probes, _, probes = _probe_run(preset, probes=True, **kw)
    _, with_both, truths, probes_both = _probe_run(preset, truth=True, probes=True, **kw)
    assert [repr(r) for r in plain] == [repr(r) for r in with_probes] == [repr(r) for r in with_both]
    for r, p, pb in zip(with_probes, probes, probes_both):
        assert (p[-1, 0], p[-1, 1]) == (r.eddy_a_um, r.eddy_b_um)             # the last row is the reading
        assert np.array_equal(p, pb)
    rows = 1 if preset == "appendix-b" else 10
    assert probes[0].shape == (rows, 2)
    if rows > 1:
        within = np.concatenate([p[:-1] for p in probes])
        assert len(np.unique(within)) > 20 and np.allclose(within / 0.1, np.round(within / 0.1), atol=1e-9)


def test_probe_sub_samples_are_the_10_khz_machines_readings():
    """Noise-free probes: the 1 kHz machine's sub-samples equal the readings of the same machine run at
    10 kHz (every sub-step a period of its own), the same commands held for 10 of its periods."""
    def machine(period_s):
        cfg = SpindleConfig(sensors=QUIET, control_period_s=period_s, added_imbalance=(ImbalanceMass(50, 35, 0.3),))
        return SimulatedSpindle(cfg, seed=2)
    slow, fast = machine(1e-3), machine(1e-4)
    probes = np.zeros((10, 2))
    for k in range(200):
        x = 30.0 * math.sin(0.07 * k)
        slow.step(-x, x, probes=probes)
        fine = np.array([(r.eddy_a_um, r.eddy_b_um) for r in (fast.step(-x, x) for _ in range(10))])
        assert np.allclose(probes, fine, rtol=0, atol=1e-9)
    assert np.ptp(probes[:, 0]) > 0.1 and np.ptp(probes[:, 1]) > 0.1     # they really move within the period


def test_probe_sub_samples_follow_the_true_motion_within_the_noise():
    """With noise, drift and 0.1 um quantisation: eq. 6.1 of the sub-samples gives the true vertical
    (truth rows / cutterhead ratio) plus the period's drift and white noise of the readings' size."""
    m, readings, truths, probes = _probe_run("family", truth=True, probes=True, n=2000, plant_seed=8,
                                             residual=None)
    err = []
    for t, p in zip(truths, probes):
        v = sensor_to_actuator_um(p[:-1, 0], p[:-1, 1])[1]
        err.append(v - t[:-1, 1] / 1.26)
    err = np.concatenate(err)
    assert abs(np.median(err)) < 0.2                               # drift: ~0.2 um (1 sigma) after 2 s at most
    detrended = err - np.convolve(err, np.ones(90) / 90, "same")   # minus the slow drift
    assert detrended[100:-100].std() == pytest.approx(math.hypot(0.05, 0.1 / math.sqrt(12)), rel=0.15)


def test_probes_array_of_the_wrong_shape_is_refused():
    m = SimulatedSpindle(SpindleConfig(), seed=0)
    with pytest.raises(SpindleConfigError, match=r"SimulatedSpindle\.step\.probes = \(9, 2\).*shape \(10, 2\)"):
        m.step(0.0, 0.0, probes=np.zeros((9, 2)))
    with pytest.raises(SpindleConfigError, match=r"probes = .*float array"):
        m.step(0.0, 0.0, probes=np.zeros((10, 2), dtype=int))
    with pytest.raises(SpindleConfigError, match=r"SimulatedSpindle\.step\.truth = "):
        m.step(0.0, 0.0, truth=[[0.0, 0.0]])
    ab = SimulatedSpindle(SpindleConfig(preset="appendix-b"), seed=0)
    with pytest.raises(SpindleConfigError, match=r"shape \(1, 2\)"):
        ab.step(0.0, 0.0, probes=np.zeros((10, 2)))
