"""Feed table: <= 50 ms ramp, speed limits, linear encoder (section 6.4)."""
import math

import pytest

from plant_sim.feed_table import FeedSpeedError, FeedTable, FeedTableConfig
from plant_sim.machine import SimulatedSpindle, SpindleConfig

pytestmark = pytest.mark.unit


def _time_to_speed(table: FeedTable, dt: float = 1e-3) -> float:
    t = 0.0
    while table.speed_mm_s != table.set_speed_mm_s:
        table.step(dt)
        t += dt
        assert t < 1.0
    return t


def test_rig_ramp_to_500_within_50_ms():
    tab = FeedTable()
    tab.set_speed(500.0)
    assert _time_to_speed(tab) <= 0.050 + 1e-9
    assert tab.config.acceleration == 10000.0  # section 6.4


def test_exact_kinematics_and_counts():
    tab = FeedTable()
    tab.set_speed(500.0)
    s = tab.step(0.02)
    assert s.speed_mm_s == pytest.approx(200.0)
    assert s.position_mm == pytest.approx(0.5 * 10000 * 0.02**2)  # 2 mm
    assert s.position_count == 200  # 0.01 mm/count
    s = tab.step(0.08)  # reaches 500 at 50 ms, then cruises 50 ms
    assert s.at_speed and s.position_mm == pytest.approx(0.5 * 10000 * 0.05**2 + 500 * 0.05)
    assert s.position_count == math.floor(s.position_mm / 0.01 + 1e-9)


def test_speed_limit_refused_not_clamped():
    tab = FeedTable()
    with pytest.raises(FeedSpeedError, match="500"):
        tab.set_speed(500.1)
    with pytest.raises(ValueError, match="speed_mm_s"):
        tab.set_speed(math.nan)
    assert tab.set_speed_mm_s == 0.0
    tab.set_speed(-500.0)  # return stroke is allowed
    assert _time_to_speed(tab) <= 0.050 + 1e-9


def test_extended_limit_up_to_1670():
    tab = FeedTable(FeedTableConfig(max_speed_mm_s=1670.0))
    tab.set_speed(1670.0)
    assert _time_to_speed(tab, 1e-4) <= 0.050 + 1e-9
    with pytest.raises(FeedSpeedError):
        tab.set_speed(1670.5)
    with pytest.raises(ValueError, match="max_speed_mm_s"):
        FeedTableConfig(max_speed_mm_s=1671.0)
    with pytest.raises(ValueError, match="acceleration_mm_s2"):
        FeedTableConfig(max_speed_mm_s=1000.0, acceleration_mm_s2=10000.0)  # 100 ms ramp


def test_machine_steps_the_feed_table_on_the_same_time_base():
    m = SimulatedSpindle(SpindleConfig(), seed=0)
    m.set_feed_speed(200.0)
    for _ in range(100):
        r = m.step(0.0, 0.0)
    assert r.time_s == pytest.approx(0.1)
    assert r.feed_speed_mm_s == 200.0
    assert r.feed_position_mm == pytest.approx(0.5 * 10000 * 0.02**2 + 200 * 0.08)
    assert r.feed_position_count == math.floor(r.feed_position_mm / 0.01 + 1e-9)
