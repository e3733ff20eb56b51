"""The driver's set-point hold (``SpindleConfig.hold``): ``linear`` ramps from the previous set-point to
the new one at the integration step; the same physics stepped once per period or ten times; the
hold's images of a sinusoidal command fall as sinc^2; refusals."""
import math

import numpy as np
import pytest

from plant_sim.machine import HOLDS, SimulatedSpindle, SpindleConfig, SpindleConfigError
from plant_sim.piezo import PiezoActuators, PiezoConfig
from plant_sim.sensors import SensorConfig

pytestmark = pytest.mark.unit

QUIET = SensorConfig(noise_std_um=0, resolution_um=0, drift_um_per_sqrt_s=0)


def test_hold_is_validated_and_linear_needs_a_physical_preset():
    assert HOLDS == ("zoh", "linear")
    with pytest.raises(SpindleConfigError, match="hold"):
        SpindleConfig(hold="cubic")
    with pytest.raises(SpindleConfigError, match="hold.*appendix-b"):
        SpindleConfig(preset="appendix-b", hold="linear")
    assert SpindleConfig().hold == "zoh"


def test_ramp_reaches_the_new_set_point_at_the_period_end_after_the_dead_time():
    pz = PiezoActuators(PiezoConfig(hysteresis_pct=0.0, input_delay_s=3e-4), 1e-3, 1e-4)
    first = pz.command_ramp(-10.0, 10.0)        # u: 0 -> 10 V, delayed by 3 sub-steps
    assert np.allclose(first, [0, 0, 0, 1, 2, 3, 4, 5, 6, 7])
    second = pz.command_ramp(-10.0, 10.0)       # held: the rest of the ramp, then 10 V
    assert np.allclose(second, [8, 9, 10, 10, 10, 10, 10, 10, 10, 10])


def _cutterhead(hold, periods, u, stepped):
    kw = dict(preset="rig", rpm=3000.0, residual=None, sensors=QUIET, hold=hold)
    if stepped:
        kw.update(control_period_s=1e-4, integration_step_s=1e-4)
    m = SimulatedSpindle(SpindleConfig(**kw), seed=3)
    out = np.empty(periods)
    prev = 0.0
    for k in range(periods):
        if stepped:                        # the ramp done outside, one 0.1 ms step at a time
            for f in np.arange(1, 11) / 10:
                r = m.step(-(prev + f * (u[k] - prev)), prev + f * (u[k] - prev))
            prev = u[k]
        else:
            r = m.step(-u[k], u[k])
        out[k] = r.cutterhead_vertical_um
    return out


def test_linear_hold_in_one_period_step_equals_the_ramp_stepped_at_10_khz():
    u = np.random.default_rng(1).uniform(-60.0, 60.0, 300)
    once = _cutterhead("linear", u.size, u, stepped=False)
    ten = _cutterhead("linear", u.size, u, stepped=True)
    assert np.max(np.abs(once - ten)) < 1e-6 * np.max(np.abs(once))
    zoh = _cutterhead("zoh", u.size, u, stepped=False)
    assert np.max(np.abs(once - zoh)) > 0.05 * np.max(np.abs(zoh))      # a different hold, visibly


@pytest.mark.parametrize("hold", HOLDS)
def test_images_of_a_held_sinusoid_fall_as_sinc_or_sinc_squared(hold):
    """u(k) = 50 cos(w k Ts) at 5000 rpm (12 samples a revolution): the response between the samples
    at harmonic 11 and 13 (1 kHz -/+ 83 Hz) against harmonic 1, each divided by the plant's own
    frequency response there, is the hold's image ratio: 1/11, 1/13 for zoh, squared for linear."""
    rpm, n_rev = 5000.0, 12
    cfg = SpindleConfig(preset="rig", rpm=rpm, residual=None, sensors=QUIET, hold=hold)
    m = SimulatedSpindle(cfg, seed=0)
    truth = np.zeros((m.truth_substeps, 2))
    revs, settle = 40, 20
    y = []
    for k in range(revs * n_rev):
        u = 50.0 * math.cos(2 * math.pi * k / n_rev)
        m.step(-u, u, truth)
        if k >= settle * n_rev:
            y.append(truth[:, 1].copy())
    y = np.concatenate(y)                        # 120 points a revolution, whole revolutions
    spec = np.fft.rfft(y) / y.size
    per_rev = y.size // (revs - settle)
    amp = np.abs(spec[np.array([1, 11, 13]) * (revs - settle)])
    plant = np.abs(m.plant.frequency_response_um_per_v(np.array([1, 11, 13]) * rpm / 60.0))
    held = amp / plant
    ratio = {11: held[1] / held[0], 13: held[2] / held[0]}
    power = 1 if hold == "zoh" else 2
    for h, r in ratio.items():
        assert r == pytest.approx((1.0 / h) ** power, rel=0.08), (h, r)
    assert per_rev == 120


def test_the_hold_sets_a_floor_under_the_imbalance_reduction_at_12_samples_a_revolution():
    """Plant 11 (second mode at 1079 Hz, next to the 1083 Hz image at 5000 rpm): no held command
    reaches 95 % with a zero-order hold; with the linear hold the floor is above 99 %.  At 1000 rpm
    (60 samples a revolution) the images are far weaker either way."""
    from plant_sim.family import draw_family_plant, hold_floor_reduction_pct
    p = draw_family_plant(11)
    zoh, linear = hold_floor_reduction_pct(p, 5000.0, "zoh"), hold_floor_reduction_pct(p, 5000.0, "linear")
    assert 90.0 < zoh < 95.0 < 99.0 < linear < 100.0
    assert hold_floor_reduction_pct(p, 1000.0, "zoh") > 99.0
    with pytest.raises(ValueError, match="samples a revolution"):
        hold_floor_reduction_pct(p, 4321.0)
