"""The camera simulation: format, optics, noise, exposure, triggering, slip."""
import math

import numpy as np
import pytest

from vision_ps import albedo as albedo_mod
from vision_ps import camera_sim as cs
from vision_ps import photometric as ph
from vision_ps import ps_equations as pse
from vision_ps.integration import detrend
from vision_ps.scene_track import SceneTrack

pytestmark = pytest.mark.unit


def _flat_scene(cam, rho=0.6, length_mm=120.0):
    """A flat, uniform surface (no marks, no texture, no roughness)."""
    pix = 1.0 / cam.px_per_mm
    rows = int(cam.height_px * 1.2) + 20
    cols = int(length_mm / pix) + 1
    field = albedo_mod.AlbedoField(0.0, pix, -rows / 2 * pix, pix,
                                   np.full((rows, cols), rho, np.float32), "flat", 0.0, 0.0)
    dx = pix / cam.oversample
    return cs.Scene(0.0, dx, np.zeros(int(length_mm / dx) + 1), field, None)


def test_defaults_are_the_new_camera_with_appendix_a_lens(thesis):
    cam = cs.CameraConfig()
    lens, sensor = thesis["appendix_a_camera"], thesis["new_camera"]
    assert [cam.width_px, cam.height_px] == sensor["image_px"]
    assert cam.px_per_mm == pytest.approx(sensor["image_px"][0] / lens["fov_mm"][0])  # 24.85 px/mm, 52 mm view
    assert cam.principal == (645.5, 481.5)  # sensor centre (Appendix A's is the old centre)
    assert cam.dist_coeffs[0] == lens["k1"] and cam.focal_px[0] == pytest.approx(lens["focal_px"][0])
    assert cam.mm_per_count == pytest.approx(thesis["table_4_2_dynamic_vs_static"]["px_per_count"] / cam.px_per_mm)


@pytest.mark.parametrize("bits,dtype", [(8, np.uint8), (12, np.uint16)])
def test_frame_format_and_bit_depth(bits, dtype):
    cam = cs.CameraConfig(height_px=64, bits=bits)
    sim = cs.CameraSim(_flat_scene(cam), cam)
    f = sim.frame(int(60 / cam.mm_per_count), 0)
    assert f.image.shape == (64, 1292) and f.image.dtype == dtype
    assert f.image.max() <= (1 << bits) - 1
    assert f.azimuth_deg == 0.0 and f.zenith_deg == 80.0 and f.light_index == 0


def test_shot_and_read_noise_follow_the_sensor_model():
    """Two frames of a flat surface: the pixel-wise difference has variance 2 (e + r^2) g^2
    (+ quantisation), the mean is e g with e = signal * t * rho (flat: I = rho cos s)."""
    cam = cs.CameraConfig(height_px=128, bits=12, prnu=0.0)
    sim = cs.CameraSim(_flat_scene(cam, rho=0.5), cam, seed=3)
    count = int(60 / cam.mm_per_count)
    a = sim.frame(count, 0).image.astype(float)
    b = sim.frame(count, 0).image.astype(float)
    e = cam.signal_e_per_s * 1e-3 * 0.5
    g = cam.max_dn / cam.full_well_e
    assert a.mean() == pytest.approx(e * g, rel=0.01)
    want = 2 * (e + cam.read_noise_e ** 2) * g * g + 2 / 12
    assert np.var(a - b) == pytest.approx(want, rel=0.05)


def test_out_of_view_workpiece_shows_the_belt():
    cam = cs.CameraConfig(height_px=32)
    sim = cs.CameraSim(_flat_scene(cam, rho=0.6, length_mm=60.0), cam)
    far = sim.frame(int(400 / cam.mm_per_count), 0).image
    near = sim.frame(int(30 / cam.mm_per_count), 0).image
    assert far.mean() < 0.15 * near.mean()


def test_motion_blur_is_the_travel_during_the_exposure(sims):
    """A box blur of v t_e along the feed: blurring over one whole mark pitch (2 mm) wipes the
    marks' shading out of the column profile; 0.05 mm barely touches it."""
    cam, scene, *_ = sims.rig("beech", (60.0,), 100.0, 3000.0, 64)
    sim = cs.CameraSim(scene, cam, seed=1)
    contrast = {}
    for blur in (0.0, 0.05, 2.0):
        rad = sim.radiance(40.0, 0, blur_mm=blur)
        prof = rad.mean(axis=0)
        contrast[blur] = np.std(detrend(prof)) / prof.mean()
    assert contrast[0.05] == pytest.approx(contrast[0.0], rel=0.02)
    assert contrast[2.0] < 0.2 * contrast[0.0]


def test_trigger_timing_and_encoder():
    """Frames at least one frame period apart; the exposure is centred v (latency + t_e/2) past
    the trigger position (what ``registration.exposure_offset_mm`` gives)."""
    from vision_ps.registration import exposure_offset_mm
    cam = cs.CameraConfig(height_px=32, trigger_jitter_s=0.0)
    step = cs.trigger_step_counts(500.0, cam)
    assert step * cam.mm_per_count / 500.0 >= 1 / 30.0
    assert (step - 1) * cam.mm_per_count / 500.0 < 1 / 30.0
    sim = cs.CameraSim(_flat_scene(cam), cam)
    f = sim.frame(5000, 1, speed_mm_s=500.0, exposure_s=2e-4)
    want = 5000 * cam.mm_per_count + exposure_offset_mm(500.0, 2e-4, cam.trigger_latency_s)
    assert f.table_mm == pytest.approx(want, abs=1e-9)


def test_slip_and_encoder_error_make_the_encoder_lie():
    cam = cs.CameraConfig(height_px=32)
    motion = cs.MotionConfig(slip_fraction=0.02, encoder_scale_error=0.001)
    sim = cs.CameraSim(_flat_scene(cam), cam, motion=motion)
    assert sim.table_mm_for_count(10000) == pytest.approx(10000 * cam.mm_per_count * 1.001 * 0.98)
    rnd = cs.CameraSim(_flat_scene(cam), cam, motion=cs.MotionConfig(slip_sd_fraction=0.05), seed=2)
    steps = [rnd.table_mm_for_count(c) for c in range(0, 20001, 1000)]
    jumps = np.diff(steps) - 1000 * cam.mm_per_count
    assert np.std(jumps) == pytest.approx(0.05 * 1000 * cam.mm_per_count, rel=0.5)


@pytest.mark.scenario
def test_undistortion_matters_for_a_strong_lens(sims):
    """With a strongly distorting lens (k1 = -0.6) the moving pair only matches after the
    eq. 4.11 correction; Appendix A's k1 moves a corner by only ~2.3 px."""
    surf, x, h = sims.ecat_profile((60.0,), 100.0, 3000.0, 110.0)
    cam = cs.CameraConfig(height_px=512, dist_coeffs=(-0.6, 0, 0, 0, 0))
    scene = cs.make_scene(x, h, camera=cam, species="beech", exposure_s=1e-4, gain_db=20, seed=1)
    sim = cs.CameraSim(scene, cam, seed=1)
    step = cs.trigger_step_counts(500.0, cam)
    e1 = int(35 / cam.mm_per_count)
    f1 = sim.frame(e1, 0, speed_mm_s=500.0, exposure_s=1e-4, gain_db=20)
    f2 = sim.frame(e1 + step, 1, speed_mm_s=500.0, exposure_s=1e-4, gain_db=20)
    got = {}
    for k1 in (-0.6, 0.0):
        rec = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm, dist_coeffs=(k1,)), f1.image.shape)
        r = rec.pair(f1.image, f2.image, step * cam.px_per_count, find_marks=False)
        t = np.interp(sim.workpiece_x_mm(r.x_mm, f1.table_mm), x, h)
        got[k1] = pse.correlation(detrend(r.height_ps_um), detrend(t))
    assert got[-0.6] > 0.99 and got[0.0] < got[-0.6] - 0.02, got
    k = cs.CameraConfig().camera_matrix
    import cv2
    corner = cv2.undistortPoints(np.array([[[0.0, 0.0]]]), k, np.array([-0.11749, 0, 0, 0, 0]), P=k)
    assert 1.5 < math.hypot(*(corner[0, 0] - 0.0)) < 4.0


@pytest.mark.scenario
def test_band_fast_path_equals_full_remap(sims):
    """The column-sum fast path (default for Appendix A's lens) gives the same column profile
    as cv2.remap of the whole frame followed by eq. 4.8."""
    cam, scene, *_ = sims.rig("oak", (60.0,), 100.0, 3000.0, 964, seed=2)
    img = cs.CameraSim(scene, cam, seed=2).frame(int(40 / cam.mm_per_count), 0).image
    fast = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm), img.shape)
    full = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm, undistort_mode="remap"), img.shape)
    assert fast.mode == "bands" and full.mode == "remap"
    a, b = fast.column_profile(img), full.column_profile(img)
    np.testing.assert_allclose(a, b, rtol=2e-3)
    ref = pse.column_average(pse.undistort(img, full.camera_matrix, [-0.11749]).astype(np.float32))
    np.testing.assert_allclose(b[5:-5], ref[5:-5], rtol=2e-3)  # cv2.undistort, eq. 4.12


def test_config_errors_name_the_field():
    with pytest.raises(cs.CameraSimError, match="bits"):
        cs.CameraConfig(bits=10).validate()
    with pytest.raises(cs.CameraSimError, match="profile"):
        cs.make_scene([0.0, 1.0], [0.0])
    cam = cs.CameraConfig(height_px=32)
    sim = cs.CameraSim(_flat_scene(cam), cam)
    with pytest.raises(cs.CameraSimError, match="light_index"):
        sim.frame(0, 5)
    with pytest.raises(cs.CameraSimError, match="exposure_s"):
        sim.frame(0, 0, exposure_s=0.0)


def test_scene_track_joins_blocks_whose_grid_drifts_by_a_hair_and_resets_on_a_real_gap():
    # The plant's blocks: 2400 samples at 0.01 mm, each starting 0.01 mm after the last one ended,
    # minus 6e-5 mm of clock drift (as recorded from the running plant).  Flooring the end used to
    # drop a sample, so every second block looked like a gap.
    track = SceneTrack(cs.CameraConfig(height_px=32))
    start = 14.8494
    for _ in range(6):
        track.add_profile(start, 0.01, np.linspace(0.0, 1.0, 2400))
        start += 24.0 - 6e-5
    assert track.resets == 0
    first, last = track.coverage_mm
    assert first == pytest.approx(14.8494) and last == pytest.approx(start - 0.01 + 6e-5, abs=0.006)
    track.add_profile(last + 0.05, 0.01, np.linspace(0.0, 1.0, 100))   # five samples missing: a gap
    assert track.resets == 1
