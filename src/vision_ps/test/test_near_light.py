"""Photometric stereo under lights at a finite distance (near_light): geometry, eq. 4.7 per pixel, the simulator's
point lights and the measured accuracy with and without flats."""
import math

import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import photometric as ph
from vision_ps import ps_equations as pse
from vision_ps.flat_sim import simulated_flats, target_frames
from vision_ps.lighting import light_direction
from vision_ps.near_light import (LightGeometry, format_positions, make_reconstructor, model_flat, near_gradient,
                                  no_flats_warning, parse_light_positions, positions_at_distance)
from vision_ps.near_light_study import highpass, run_case

pytestmark = pytest.mark.unit

NEAR_300 = positions_at_distance(300.0, 80.0, (0.0, 180.0, 150.0))


def test_eq_4_7_per_pixel_is_eq_4_7_for_collimated_lights():
    rng = np.random.default_rng(0)
    i1, i2 = rng.uniform(50, 200, 64), rng.uniform(50, 200, 64)
    t = [light_direction(80.0, a)[0] / light_direction(80.0, a)[2] for a in (0.0, 180.0)]
    np.testing.assert_allclose(near_gradient(i1, i2, t[0], t[1]), pse.ps_gradient(i1, i2, 80.0, 0.0, 180.0),
                               rtol=1e-12)


def test_eq_4_7_per_pixel_recovers_the_slope_under_point_lights():
    g = LightGeometry(80.0, (0.0, 180.0), NEAR_300[:2])
    x = np.linspace(-26.0, 26.0, 101)
    p = 0.02 * np.sin(x)                                   # slopes of cuttermarks
    j = []
    for k in (0, 1):
        sx, sy, sz, e = g.vectors(k, x, np.zeros_like(x))
        shade = (-p * sx + sz) / np.sqrt(1 + p * p)         # eq. 4.1, q = 0
        j.append(0.6 * e * shade / (e * sz))                # frame / flat (albedo 0.6 over the target's)
    got = near_gradient(j[0], j[1], g.slope_ratio(0, x), g.slope_ratio(1, x))
    np.testing.assert_allclose(got, p, atol=1e-7)          # the light vectors are float32


def test_positions_are_parsed_or_refused_with_what_was_expected():
    assert parse_light_positions("collimated") is None and parse_light_positions("") is None
    text = format_positions(NEAR_300)
    assert np.allclose(parse_light_positions(text, 3), NEAR_300, atol=1e-3)
    for bad, words in (("1,2;3,4,5", "is not x,y,z"), ("1,0,-5;2,0,5", "z > 0"), ("1,0,5", "one per light"),
                       ("a,b,c;1,2,3", "is not x,y,z"), ("1,0,5;nan,0,5", "is not x,y,z")):
        with pytest.raises(ValueError, match=words):
            parse_light_positions(bad, where="light_positions_mm")
    with pytest.raises(ValueError, match=r"expected one per light \(3\)"):
        parse_light_positions(format_positions(NEAR_300[:2]), 3)


def test_positions_that_contradict_the_zenith_and_azimuths_are_named():
    assert LightGeometry(80.0, (0.0, 180.0, 150.0), NEAR_300).problem() is None
    swapped = (NEAR_300[1], NEAR_300[0])
    assert "azimuth 180.0" in LightGeometry(80.0, (0.0, 180.0), swapped).problem()
    assert "zenith" in LightGeometry(70.0, (0.0, 180.0), NEAR_300[:2]).problem()
    with pytest.raises(ph.PSError, match="light_positions_mm"):
        make_reconstructor(ph.PSConfig(px_per_mm=24.85), (64, 256), LightGeometry(70.0, (0.0, 180.0), NEAR_300[:2]))


def test_the_simulated_target_follows_inverse_square_and_the_light_direction():
    # a flat white target under a point light: its frames / the isotropic point-source model are flat but for
    # the sensor's PRNU and noise (falloff 0), and a cos^m LED dims the field's edges by the fall-off alone
    cam = cs.CameraConfig(width_px=1292, height_px=32, bits=12, prnu=0.0).validate()
    for k in (0, 1):
        lights = cs.LightConfig(positions_mm=NEAR_300, falloff_exponent=0.0)
        img = np.mean(target_frames(cam, lights, k, 4, exposure_s=1e-3, gain_db=None, camera_seed=3), axis=0)
        sim = cs.CameraSim(None, cam, lights, seed=3)
        model = model_flat(lights.geometry, k, sim._obj_x_mm, sim._obj_y_mm)
        ratio = (img / model).mean(axis=0)
        assert np.ptp(ratio[20:-20]) / ratio.mean() < 0.01          # the model's 1/r^2 s_z shape, within noise
        assert np.ptp(img.mean(axis=0)) / img.mean() > 0.25         # while the field itself varies by > 25 %
        narrow = cs.LightConfig(positions_mm=NEAR_300, falloff_exponent=20.0)
        img20 = np.mean(target_frames(cam, narrow, k, 4, exposure_s=1e-3, gain_db=None, camera_seed=3), axis=0)
        fall = narrow.geometry.falloff(k, sim._obj_x_mm, sim._obj_y_mm, 20.0)
        np.testing.assert_allclose((img20 / img).mean(axis=0)[20:-20], fall.mean(axis=0)[20:-20], rtol=0.01)


def test_flats_of_the_same_camera_remove_its_fixed_pattern():
    cam = cs.CameraConfig(width_px=256, height_px=32, bits=12, prnu=0.02).validate()
    lights = cs.LightConfig(positions_mm=NEAR_300)
    flat = simulated_flats(cam, lights, exposure_s=1e-3, gain_db=None, camera_seed=5, frames=32)[0]
    frame = target_frames(cam, lights, 0, 1, exposure_s=1e-3, gain_db=None, camera_seed=5, noise_seed=9)[0]
    other = simulated_flats(cam, lights, exposure_s=1e-3, gain_db=None, camera_seed=6, frames=32)[0]
    same, wrong = frame / flat.mean_dn, frame / other.mean_dn
    assert same.std() / same.mean() < 0.5 * wrong.std() / wrong.mean()   # PRNU 2 % divided out, or doubled


def test_highpass_removes_long_waves_and_keeps_cuttermarks():
    x = np.arange(0, 40, 0.04)
    marks, wave = np.sin(2 * np.pi * x / 2.0), 5 * np.sin(2 * np.pi * x / 80.0)
    hp = highpass(marks + wave, 0.04)
    assert pse.correlation(hp[100:-100], marks[100:-100]) > 0.999


def test_no_flats_warning_only_for_near_lights_without_flats():
    near = LightGeometry(80.0, (0.0, 180.0), NEAR_300[:2])
    assert "without flats" in no_flats_warning(near, False) and "300 mm" in no_flats_warning(near, False)
    assert no_flats_warning(near, True) == "" and no_flats_warning(LightGeometry(), False) == ""


@pytest.fixture(scope="module")
def near_300_case():
    return run_case(300.0, surfaces=1, pairs=1, flat_frames=16, seed=3)


def test_point_lights_at_0_3_m_with_flats_meet_the_bars(near_300_case):
    after = near_300_case["positions_flats"]
    assert after["corr_min"] >= 0.99 and after["runout_worst_um_max"] <= 0.1


def test_point_lights_at_0_3_m_solved_as_collimated_lose_the_knives_depths(near_300_case):
    before = near_300_case["collimated_model"]
    assert before["corr_max"] < 0.5 and before["runout_worst_um_max"] > 0.3
    assert before["corr_highpass_min"] < near_300_case["positions_flats"]["corr_highpass_min"]


def test_collimated_lights_keep_their_accuracy_through_the_near_light_path():
    case = run_case(None, surfaces=1, pairs=1, flat_frames=16, seed=4)
    for m in ("collimated_model", "positions_flats"):
        assert case[m]["corr_min"] >= 0.99 and case[m]["runout_worst_um_max"] <= 0.1, m
    assert math.isclose(case["collimated_model"]["corr_min"], case["positions_no_flats"]["corr_min"])
