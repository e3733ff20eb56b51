"""Actuator pair: range, invalid commands, hysteresis (section 6.3), dead time, push-pull."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.piezo import PiezoActuators, PiezoConfig, PrandtlIshlinskii
from plant_sim.sensors import SensorConfig
from plant_sim.spindle_dynamics import PlantConfigError

pytestmark = pytest.mark.unit

QUIET = SensorConfig(noise_std_um=0, resolution_um=0, drift_um_per_sqrt_s=0)


def test_clamp_and_count():
    p = PiezoActuators(PiezoConfig(hysteresis_pct=0, input_delay_s=0), 1e-3, 1e-4)
    p.command(200.0, -300.0)
    assert (p.applied_b_v, p.applied_d_v) == (150.0, -150.0)
    assert p.clamped_count == 2 and p.nonfinite_count == 0
    p.command(150.0, -150.0)  # exactly at the limit is in range
    assert p.clamped_count == 2


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "x", None])
def test_nonfinite_commands_are_held_and_counted(bad):
    p = PiezoActuators(PiezoConfig(hysteresis_pct=0, input_delay_s=0), 1e-3, 1e-4)
    p.command(-20.0, 20.0)
    first, second = p.command(bad, bad)
    assert (p.applied_b_v, p.applied_d_v) == (-20.0, 20.0)
    assert p.nonfinite_count == 2 and p.clamped_count == 0
    assert (first, second) == (20.0, 20.0)  # drive keeps the last valid push-pull value


def test_nan_is_never_integrated_by_the_machine():
    cfg = SpindleConfig(sensors=QUIET)
    a, b = SimulatedSpindle(cfg, seed=4), SimulatedSpindle(cfg, seed=4)
    for k in range(50):
        ra = a.step(-30.0, 30.0) if k < 10 else a.step(math.nan, 30.0 if k % 2 else math.inf)
        rb = b.step(-30.0, 30.0)
        assert math.isfinite(ra.front_bearing_vertical_um)
        assert ra.front_bearing_vertical_um == rb.front_bearing_vertical_um
    assert ra.nonfinite_count == 60 and ra.clamped_count == 0  # 40 NaN (B) + 20 inf (D)


def test_hysteresis_loop_width_is_10_to_12_percent():
    op = PrandtlIshlinskii(11.0, 150.0, 8)
    assert 10.0 <= op.hysteresis_pct_measured() <= 12.0
    assert PrandtlIshlinskii(0.0, 150.0).hysteresis_pct_measured() == pytest.approx(0.0, abs=1e-9)


def test_hysteresis_through_the_machine_quasi_static_triangle():
    """0 -> 150 -> 0 V push-pull triangle, 1 s per ramp (section 6.3 used 5 V/s; quasi-static)."""
    m = SimulatedSpindle(SpindleConfig(residual=None, sensors=QUIET), seed=0)
    up = np.linspace(0, 150, 1001)
    volts = np.concatenate([up, up[::-1]])
    y = []
    for u in volts:
        y.append(m.step(-u, u).front_bearing_vertical_um)
    lag = 3  # compare displacement with the command of ~2 ms earlier (dead time + response)
    y = np.array(y[lag:])
    v = volts[:-lag]
    asc, desc = y[:1001 - lag], y[1001 - lag:]
    grid = np.linspace(10, 140, 131)
    ya = np.interp(grid, v[:1001 - lag], asc)
    yd = np.interp(grid, v[1001 - lag:][::-1], desc[::-1])
    width_pct = 100 * np.max(yd - ya) / y.max()
    assert 9.5 <= width_pct <= 12.5
    # virgin-curve secant at 150 V: 0.140 um/V (unit least-squares slope over Table 6.1's 40-124 V)
    assert y.max() == pytest.approx(0.133 * 150, rel=0.08)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-150, 150), min_size=1, max_size=40))
def test_hysteresis_is_rate_independent_and_odd(path):
    """Refining the voltage path in monotone sub-steps does not change the output (rate independence);
    the push-pull pair is odd-symmetric."""
    coarse, fine = PrandtlIshlinskii(11, 150), PrandtlIshlinskii(11, 150)
    prev = 0.0
    for v in path:
        yc = coarse.apply((v, -v))
        for w in np.linspace(prev, v, 7)[1:]:
            yf = fine.apply((w, -w))
        prev = v
        assert yc[0] == pytest.approx(yf[0], abs=1e-9)
        assert yc[0] == pytest.approx(-yc[1], abs=1e-9)


def test_dead_time_fifo():
    p = PiezoActuators(PiezoConfig(hysteresis_pct=0, input_delay_s=1e-3), 1e-3, 1e-4)
    assert (p.delay_periods, p.input_switch_substep) == (1, 0)
    assert p.command(-10, 10)[1] == 0.0  # the 1 ms dead time: not yet
    assert p.command(-20, 20)[1] == 10.0
    p = PiezoActuators(PiezoConfig(hysteresis_pct=0, input_delay_s=1e-3), 1e-4, 1e-4)  # 10 kHz
    out = [p.command(-1, 1)[1] for _ in range(11)]
    assert out == [0.0] * 10 + [1.0]
    p = PiezoActuators(PiezoConfig(hysteresis_pct=0, input_delay_s=5e-4), 1e-3, 1e-4)  # half a period
    assert (p.delay_periods, p.input_switch_substep) == (0, 5)
    assert p.command(-10, 10) == (0.0, 10.0)
    assert p.command(-30, 30) == (10.0, 30.0)


def test_push_pull_combination():
    p = PiezoActuators(PiezoConfig(hysteresis_pct=0, input_delay_s=0), 1e-3, 1e-4)
    assert p.command(-40, 40)[1] == 40.0   # V_D = +u, V_B = -u -> u
    assert p.command(0, 40)[1] == 20.0     # D alone -> half
    assert p.command(40, 0)[1] == -20.0    # B pushes down


def test_table_6_1_static_displacements():
    """Each Table 6.1 voltage from the virgin state: front bearing vs sensor reading, cutterhead ratio.

    Hysteresis makes the virgin curve convex, so small voltages read up to ~10 % low (Table 6.1 itself
    is linear within 1 %: the thesis' 10-12 % hysteresis and its linear table cannot both hold)."""
    rows = [(40, 5.30), (75, 10.00), (107, 14.30), (124, 16.50), (-80, -10.70), (-117, -15.60)]
    for volt, sensor_um in rows:
        m = SimulatedSpindle(SpindleConfig(residual=None, sensors=QUIET), seed=0)
        for _ in range(60):
            r = m.step(-volt, volt)
        assert r.front_bearing_vertical_um == pytest.approx(sensor_um, rel=0.10)
        assert r.cutterhead_vertical_um / r.front_bearing_vertical_um == pytest.approx(1.26)


def test_config_validation():
    with pytest.raises(PlantConfigError, match="hysteresis_pct"):
        PiezoConfig(hysteresis_pct=-1)
    with pytest.raises(ValueError, match="voltage_limit_v"):
        PiezoConfig(voltage_limit_v=math.nan)
    with pytest.raises(PlantConfigError, match="input_delay_s"):
        PiezoActuators(PiezoConfig(input_delay_s=1.5e-4 / 3), 1e-3, 1e-4)
