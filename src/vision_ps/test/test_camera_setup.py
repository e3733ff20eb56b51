"""camera_setup: the start-up check's arithmetic, its refusals and the sensor's frame rate against rows read."""
import math

import pytest

from vision_ps import camera_setup as cset

pytestmark = pytest.mark.unit

PX_PER_MM = 1292 / 52.0


def test_guppy_pro_frame_time_model_matches_the_manuals_table():
    t = cset.GUPPY_PRO_F125
    # 1 / (189.28 + R 33.19 + (978 - R) 5.03) us: the manual's CCD column 31.00, 117.82, 193.61 fps
    assert t.max_fps(964) == pytest.approx(31.00, abs=0.01)
    assert t.max_fps(120) == pytest.approx(117.82, abs=0.02)
    assert t.max_fps(2) == pytest.approx(193.61, abs=0.02)
    # rows_for_fps is the inverse: the most rows still reaching the rate
    rows = t.rows_for_fps(110.0)
    assert t.max_fps(rows) >= 110.0 > t.max_fps(rows + 1)
    assert t.rows_for_fps(30.0) == 964 and t.rows_for_fps(250.0) == 0


def test_check_numbers_by_hand_at_1670_mm_s():
    s = cset.CameraSetup(fps=110.0, exposure_us=100.0, rows=128, strobe_us=20.0, strobe_overdrive=5.0)
    c = cset.check_setup(1670.0, s)
    assert c.ok
    assert c.spacing_mm == pytest.approx(1670.0 / 110.0)                 # 15.18 mm (eq. 4.14)
    assert c.shift_px == pytest.approx(15.1818 * PX_PER_MM, rel=1e-4)    # 377.2 px (eq. 4.15)
    assert c.common_px == 1292 - 378
    assert c.frame_overlap == pytest.approx(1 - 15.1818 / 52.0, rel=1e-4)
    assert c.stitch_px == pytest.approx(1292 - 2 * 377.2, abs=0.1)       # two lights: every frame pairs
    assert c.blur_mm == pytest.approx(1670.0 * 20e-6)                    # 33.4 um: the strobe, not the shutter
    assert c.blur_px == pytest.approx(0.0334 * PX_PER_MM)
    assert c.light_ratio == pytest.approx(20e-6 * 5 / 1e-3)              # 0.1 of the 1 ms light
    assert c.gain_db_needed == pytest.approx(20.0)
    three = cset.check_setup(1670.0, cset.CameraSetup(fps=110.0, exposure_us=35.0, rows=128, lights=3))
    assert three.stitch_px == pytest.approx(1292 - 4 * 377.2, abs=0.1)   # (0, 1) pairs every third frame
    assert "gaps between successive pairs" in three.summary()


def test_refuses_the_thesis_camera_at_1670_with_numbers_and_remedies():
    c = cset.check_setup(1670.0, cset.CameraSetup(fps=30.0, exposure_us=1000.0, rows=964))
    assert not c.ok
    text = "; ".join(c.problems)
    assert "55.7 mm apart" in text and "0 common columns" in text
    assert "motion blur 1670 um = 41.5 px" in text
    need = 1670.0 * PX_PER_MM / (1292 - 16)
    assert any(f">= {need:.0f} fps" in h for h in c.suggestions)
    assert any("<= 120 us" in h for h in c.suggestions)     # 10 % of 2 mm at 1670 mm/s: 0.2 / 1670 s
    with pytest.raises(cset.SetupError, match="try >= 33 fps"):
        c.raise_if_unworkable()


def test_refuses_a_rate_the_sensor_cannot_reach_at_that_roi():
    c = cset.check_setup(500.0, cset.CameraSetup(fps=150.0, exposure_us=35.0, rows=128))
    msg = "; ".join(c.problems)
    top = cset.GUPPY_PRO_F125.max_fps(128)
    assert f"above the {top:.1f} fps" in msg and f"at most {cset.GUPPY_PRO_F125.rows_for_fps(150.0)} rows" in msg
    c = cset.check_setup(500.0, cset.CameraSetup(fps=300.0, exposure_us=35.0, rows=16))
    assert "no ROI reaches 300 fps" in "; ".join(c.problems)
    # a faster sensor (stated by its own timing) can
    fast = cset.SensorTiming(name="fast", overhead_us=50.0, line_us=2.0, dump_line_us=0.0, rows_total=964)
    assert cset.check_setup(500.0, cset.CameraSetup(fps=300.0, exposure_us=35.0, rows=128, timing=fast)).ok


def test_refuses_exposure_and_strobe_the_camera_cannot_do():
    c = cset.check_setup(100.0, cset.CameraSetup(fps=30.0, exposure_us=20.0, rows=128))
    assert any("below the 35 us" in p for p in c.problems)
    c = cset.check_setup(100.0, cset.CameraSetup(fps=30.0, exposure_us=40.0, rows=128, strobe_us=50.0))
    assert any("longer than the 40 us exposure" in p for p in c.problems)
    c = cset.check_setup(100.0, cset.CameraSetup(fps=100.0, exposure_us=20000.0, rows=128))
    assert any("frame period" in p for p in c.problems)
    with pytest.raises(cset.SetupError, match="rows 0"):
        cset.check_setup(100.0, cset.CameraSetup(rows=0))
    with pytest.raises(cset.SetupError, match="feed speed"):
        cset.check_setup(math.nan, cset.CameraSetup())


def test_blur_limit_is_a_tenth_of_the_mark_pitch():
    limit_us = 0.1 * 2.0 / 1670.0 * 1e6                      # 119.8 us
    below = cset.CameraSetup(fps=110.0, exposure_us=0.98 * limit_us, rows=128)
    above = cset.CameraSetup(fps=110.0, exposure_us=1.02 * limit_us, rows=128)
    assert cset.check_setup(1670.0, below).ok
    c = cset.check_setup(1670.0, above)
    assert not c.ok and "expected <= 200 um (10 % of the 2 mm mark pitch)" in c.problems[0]
    assert cset.check_setup(1670.0, above, pitch_mm=3.0).ok  # coarser marks tolerate more
    with pytest.raises(cset.SetupError, match="mark pitch"):
        cset.check_setup(1670.0, below, pitch_mm=0.0)
