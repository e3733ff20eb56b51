"""SurfaceRecorder: blocks of revolutions cut from a recorded trajectory, placed on the workpiece."""
import math

import numpy as np
import pytest

from plant_sim import ecat
from plant_sim.surface_recorder import SurfaceRecorder

pytestmark = pytest.mark.unit

RADII = (60.0, 59.988, 59.998, 60.001)
COUNTS = (60, 560, 1060, 1560)


def _record(recorder, rpm, feed_mm_s, seconds, vertical=lambda t: 0.0, dt=1e-3, angle0=1.0, feed0_mm=5.0):
    omega = 2 * math.pi * rpm / 60
    profiles = []
    for k in range(int(seconds / dt)):
        t = k * dt
        p = recorder.add(t, (angle0 + omega * t) % (2 * math.pi), vertical(t), 0.0, feed0_mm + feed_mm_s * t)
        if p is not None:
            profiles.append(p)
    return profiles


def test_successive_blocks_tile_the_workpiece():
    rec = SurfaceRecorder(RADII, COUNTS, 1000.0, 133.0, revs_per_profile=2)
    profiles = _record(rec, 1000.0, 133.0, 1.0)
    assert len(profiles) >= 5
    block_mm = 2 * 133.0 * 60 / 1000.0       # two revolutions of feed
    starts = np.array([p.start_position_mm for p in profiles])
    np.testing.assert_allclose(np.diff(starts), block_mm, atol=1e-6)
    assert [p.first_revolution for p in profiles[:3]] == [0, 2, 4]


def test_zero_motion_block_equals_the_simulator_and_vibration_changes_it():
    rec = SurfaceRecorder(RADII, COUNTS, 1000.0, 133.0, revs_per_profile=3, spacing_mm=0.01)
    still = _record(rec, 1000.0, 133.0, 0.6)[0]
    angles = [2 * math.pi * (c - COUNTS[0]) / 2000 for c in COUNTS]
    expected = ecat.simulate_surface(ecat.CuttingParams(RADII, 133.0, 1000.0), revs=3, knife_angles_rad=angles)
    np.testing.assert_allclose(still.heights_um, ecat.resample_uniform(expected, 0.01)[1], atol=1e-9)
    rec = SurfaceRecorder(RADII, COUNTS, 1000.0, 133.0, revs_per_profile=3, spacing_mm=0.01)
    shaken = _record(rec, 1000.0, 133.0, 0.6, vertical=lambda t: 5.0 * math.sin(2 * math.pi * 1000 / 60 * t))[0]
    assert shaken.surface.visible_knives != still.surface.visible_knives or \
        not np.allclose(shaken.heights_um[:100], still.heights_um[:100], atol=0.1)


def test_knife_count_mismatch_is_refused():
    with pytest.raises(ValueError, match="one per knife"):
        SurfaceRecorder(RADII, COUNTS[:3], 1000.0, 133.0)


def test_wood_cut_while_the_table_accelerates_is_not_passed_off_as_steady_feed():
    """The table ramps to 500 mm/s in 50 ms (section 6.4), five revolutions at 6000 rpm: the first block
    starts a lead-in revolution after the table reached speed and equals the simulator's steady cut."""
    rpm, feed, accel = 6000.0, 500.0, 10000.0
    rec = SurfaceRecorder(RADII, COUNTS, rpm, feed, revs_per_profile=3, spacing_mm=0.01)
    omega, ramp_s = 2 * math.pi * rpm / 60, feed / accel
    first = None
    for k in range(2000):
        t = k * 1e-4
        v = min(feed, accel * t)
        x = 0.5 * accel * t * t if t < ramp_s else 0.5 * accel * ramp_s ** 2 + feed * (t - ramp_s)
        first = rec.add(t, (1.0 + omega * t) % (2 * math.pi), 0.0, 0.0, x, v)
        if first is not None:
            break
    assert first is not None and rec.samples_off_speed == int(math.ceil(ramp_s / 1e-4))
    angles = [2 * math.pi * (c - COUNTS[0]) / 2000 for c in COUNTS]
    steady = ecat.simulate_surface(ecat.CuttingParams(RADII, feed, rpm), revs=3, knife_angles_rad=angles)
    np.testing.assert_allclose(first.heights_um, ecat.resample_uniform(steady, 0.01)[1], atol=1e-9)
    assert first.start_position_mm > 0.5 * accel * ramp_s ** 2    # on wood cut after the ramp
