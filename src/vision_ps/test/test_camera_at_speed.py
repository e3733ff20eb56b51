"""Frames at industrial feed speed: strobe rendering, and sample_frames -> planer-ps at 1.67 m/s."""
import json
import shlex

import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import sample_frames
from vision_ps.ps_cli import main as planer_ps

pytestmark = pytest.mark.unit

FAST = ["--speed-mm-s", "1670", "--fps", "110", "--rows", "128", "--exposure-us", "100", "--strobe-us", "20",
        "--strobe-overdrive", "10"]


def _flat_sim(camera):
    x = np.linspace(0.0, 200.0, 4001)
    scene = cs.make_scene(x, np.zeros_like(x), camera=camera, species="beech", roughness_um=0.0, seed=3)
    return cs.CameraSim(scene, camera, seed=3)


def test_strobe_sets_the_lit_time_the_blur_and_the_signal():
    base = dict(height_px=32, trigger_jitter_s=0.0, strobe_jitter_s=0.0, exposure_us=200.0)
    cont = _flat_sim(cs.CameraConfig(**base))
    strobed = _flat_sim(cs.CameraConfig(**base, strobe_us=20.0, strobe_overdrive=5.0))
    count = int(100.0 / cont.camera.mm_per_count)
    a = cont.frame(count, 0, speed_mm_s=1670.0)
    b = strobed.frame(count, 0, speed_mm_s=1670.0)
    assert a.exposure_s == pytest.approx(200e-6) and b.exposure_s == pytest.approx(20e-6)
    trig = count * cont.camera.mm_per_count
    assert a.table_mm == pytest.approx(trig + 1670.0 * (10e-6 + 100e-6))   # latency + exposure / 2
    assert b.table_mm == pytest.approx(trig + 1670.0 * (10e-6 + 10e-6))    # latency + pulse / 2
    # signal ~ lit time x overdrive: 20 us x 5 = half the 200 us continuous light
    ratio = b.image.astype(float).mean() / a.image.astype(float).mean()
    assert ratio == pytest.approx(0.5, rel=0.03)
    with pytest.raises(cs.CameraSimError, match="strobe_us"):
        cs.CameraConfig(exposure_us=30.0, strobe_us=40.0).validate()


def test_motion_blur_integrates_the_footprint_over_v_t():
    """A sharp albedo step: its 10-90 % edge in the image widens by about v t (a box of v t px)."""
    cam = cs.CameraConfig(height_px=16, trigger_jitter_s=0.0, exposure_us=400.0, prnu=0.0, read_noise_e=0.0)
    x = np.linspace(0.0, 200.0, 4001)
    scene = cs.make_scene(x, np.zeros_like(x), camera=cam, species="beech", roughness_um=0.0, seed=3)
    scene.albedo.values[:] = 0.5
    cols = np.arange(scene.albedo.values.shape[1]) * scene.albedo.du_mm + scene.albedo.u0_mm
    scene.albedo.values[:, cols > 100.0] = 0.1
    sim = cs.CameraSim(scene, cam, seed=3, view_offset_mm=0.0)

    def edge_px(speed):
        rad = sim.radiance(100.0 + 0.0, 0, speed * 400e-6).mean(axis=0)
        lo, hi = rad.min(), rad.max()
        t = (rad - lo) / (hi - lo)
        return np.count_nonzero((t > 0.1) & (t < 0.9))

    blur_px = 1670.0 * 400e-6 * cam.px_per_mm          # 16.6 px
    widened = edge_px(1670.0) - edge_px(0.0)
    assert widened == pytest.approx(0.8 * blur_px, abs=2.0)   # 10-90 % of a box of width b: 0.8 b


def test_sample_frames_at_1670_mm_s_reconstructs_with_planer_ps(tmp_path, capsys):
    """The Guppy PRO F-125 at 128 rows, 110 fps, a 20 us strobe (10x overdrive): marks within 0.05 mm of the
    2 mm pitch, profile correlation with the truth >= 0.98 (as the 50 mm/s default set-up)."""
    assert sample_frames.main([str(tmp_path)] + FAST) == 0
    printed = capsys.readouterr().out.splitlines()
    assert "overlap 71 %" in printed[3] and "blur 33.4 um" in printed[3]
    argv = shlex.split(printed[1])
    assert argv[0] == "planer-ps" and planer_ps(argv[1:]) == 0
    d = json.loads(capsys.readouterr().out)
    widths = np.array([m["width_mm"] for m in d["marks"]])
    assert len(widths) >= 15
    np.testing.assert_allclose(widths, 2.0, atol=0.05)
    cmp = sample_frames.compare_with_truth(tmp_path, d)
    assert cmp["profile_corr"] >= 0.98 and cmp["width_error_max_mm"] <= 0.05


def test_sample_frames_refuses_the_30_fps_camera_at_speed_with_the_numbers(tmp_path, capsys):
    assert sample_frames.main([str(tmp_path), "--speed-mm-s", "1670"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "0 common columns" in err and "try >= 33 fps" in err
    assert not (tmp_path / "frame0.png").exists()
    assert sample_frames.main([str(tmp_path), "--speed-mm-s", "1670", "--fps", "300", "--rows", "64",
                               "--exposure-us", "35"]) == 2
    assert "above the 144.7 fps" in capsys.readouterr().err
    assert sample_frames.main([str(tmp_path), "--speed-mm-s", "6000"]) == 2
    assert "expected 0 < v <= 5000" in capsys.readouterr().err


@pytest.mark.scenario
@pytest.mark.parametrize("speed_mm_s,fps,rows,overdrive,gain_db", [(1670.0, 110.0, 128, 10.0, 14.0),
                                                              (3300.0, 140.0, 72, 20.0, 8.0)])
def test_sim_source_and_pair_pipeline_hold_at_speed(speed_mm_s, fps, rows, overdrive, gain_db):
    """dps_camera's sim source triggered by the feed encoder at speed (Guppy PRO F-125 rates at that many rows,
    a 20 us strobe), into the pair pipeline: every frame pairs, the stitched profile's marks are the 2 mm of
    the cut, and every 25 mm of it (half a field of view) correlates with the truth >= 0.98."""
    from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
    from vision_ps import frame_sources as fs
    from vision_ps.integration import detrend
    from vision_ps.pair_pipeline import Frame, PairPipeline, PipelineConfig
    from vision_ps.ps_equations import correlation
    surf = simulate_surface(CuttingParams((60.0,), 100.0, 3000.0), revs=120)      # 2 mm marks, 240 mm
    x, h = resample_uniform(surf, 0.005)
    params = dict(source="sim", device="0", folder="", encoder_csv="encoders.csv", fps=fps, species="oak",
                  exposure_s=100e-6, strobe_us=20.0, strobe_overdrive=overdrive, gain_db=gain_db, bits=8, seed=2,
                  lights=2, zenith_deg=80.0, azimuths_deg=[0.0, 180.0, 150.0], cutterhead_offset_mm=100.0,
                  width_px=1292, height_px=rows, fov_mm=52.0, trigger_step_counts=0, max_frames=8,
                  feed_speed_mm_s=speed_mm_s)
    src = fs.make_frame_source(params)
    mm_per_count = 0.2425 / (1292 / 52.0)
    list(src.add_ground_truth(float(x[0]), float(x[1] - x[0]), h))
    pipe = PairPipeline(PipelineConfig(mm_per_count=mm_per_count, width_px=1292, height_px=rows, bits=8,
                                       knife_radius_mm=60.0, rpm=3000.0, feed_mm_s=100.0,
                                       knife_positions_counts=(60,), profile_every_pairs=7))
    dt = 1e-3                                                # feed samples at 1 kHz
    frames, profiles = [], []
    for k in range(400):
        pos_mm = 105.0 + speed_mm_s * dt * k                 # first view just inside the cut
        count = int(round(pos_mm / mm_per_count))
        pipe.on_feed(k, count * mm_per_count, speed_mm_s, mm_per_count)
        for f in src.on_feed(count, speed_mm_s, mm_per_count):
            frames.append(f)
            profiles += pipe.add_frame(Frame(f.image, len(frames) - 1, f.light_index, f.encoder_count,
                                             f.px_per_mm, f.exposure_s))
        if src.finished:
            break
    assert len(frames) == 8 and src.setup_check.ok and src.counters()["blur_px"] == pytest.approx(
        speed_mm_s * 20e-6 * 1292 / 52.0, rel=1e-3)
    assert pipe.pairs == 7 and pipe.skipped["missing_partner"] == 1 and sum(pipe.skipped.values()) == 1
    assert len(profiles) == 1
    p = profiles[0]
    widths = np.asarray(p.measurement.marks.width_mm)
    assert len(widths) >= 45
    np.testing.assert_allclose(widths, 2.0, atol=0.05)
    xs, z = p.x_mm, p.measurement.height
    corr = [correlation(detrend(z[m]), detrend(np.interp(xs[m], x, h)))
            for a in np.arange(xs[0], xs[-1] - 25.0, 12.5) if (m := (xs >= a) & (xs < a + 25.0)).any()]
    assert len(corr) >= 6 and min(corr) >= 0.98


def test_sample_frames_lengthens_the_workpiece_for_many_fast_frames(tmp_path, capsys):
    assert sample_frames.main([str(tmp_path), "--frames", "16", "--rows", "16"] + FAST[:4] + FAST[6:]) == 0
    truth = np.loadtxt(tmp_path / "truth.csv", delimiter=",", skiprows=1)
    step_mm = json.loads((tmp_path / "setup.json").read_text())["trigger_step_counts"] * 0.2425 / (1292 / 52.0)
    assert truth[-1, 0] - truth[0, 0] >= 15 * step_mm + 52.0 > 150.0    # the frames' travel and a field
    assert (tmp_path / "frame15.png").is_file()


def test_folder_frames_report_the_strobe_as_their_lit_time(tmp_path):
    import cv2
    from vision_ps import frame_sources as fs
    assert cv2.imwrite(str(tmp_path / "a.png"), np.arange(64 * 32, dtype=np.uint16).reshape(32, 64) % 256)
    (tmp_path / "encoders.csv").write_text("file,encoder_count,light_index\na.png,5,0\n")
    camera = cs.CameraConfig(width_px=64, height_px=32, exposure_us=100.0, strobe_us=20.0)
    src = fs.FolderFrameSource(str(tmp_path), camera=camera, exposure_s=100e-6)
    assert src.poll()[0].exposure_s == pytest.approx(20e-6)


def test_line_scan_with_alternating_lights_reconstructs_at_1670_mm_s():
    """A line per 2 encoder counts (85.6 kHz at 1.67 m/s), lights alternating line by line, 10 us lines: the
    two lights' lines are a pair half a column apart; marks within 0.05 mm, correlation >= 0.98."""
    from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
    from vision_ps import photometric as ph
    from vision_ps import ps_equations as pse
    from vision_ps.integration import detrend
    surf = simulate_surface(CuttingParams((60.0,), 100.0, 3000.0), revs=60)
    x, h = resample_uniform(surf, 0.005)
    cam = cs.CameraConfig(height_px=64)
    sim = cs.CameraSim(cs.make_scene(x, h, camera=cam, species="oak", seed=1), cam, seed=2)
    first = int((x[0] + 10.0) / cam.mm_per_count)
    ls = sim.line_scan(first, 2400, 2, speed_mm_s=1670.0, exposure_s=10e-6, light_gain=20.0, gain_db=14.0)
    assert ls.image1.shape == ls.image2.shape == (64, 1200) and ls.shift_px == 0.5
    assert ls.px_per_mm == pytest.approx(1.0 / (4 * cam.mm_per_count))
    cfg = ph.PSConfig(px_per_mm=ls.px_per_mm, dist_coeffs=(0.0,), radius_mm=60.0, cut_feed_mm_s=100.0, rpm=3000.0)
    res = ph.Reconstructor(cfg, ls.image1.shape).pair(ls.image1, ls.image2, ls.shift_px)
    widths = np.asarray(res.marks.width_mm)
    assert len(widths) >= 20
    np.testing.assert_allclose(widths, 2.0, atol=0.05)
    n = ls.image1.shape[1]
    x_cols = ls.table_mm[0::2][::-1] - sim.view_offset_mm          # image 1's column j: line 2 (n - 1 - j)
    truth = np.interp(np.interp(res.x_mm, np.arange(n) / ls.px_per_mm, x_cols), x, h)
    assert pse.correlation(detrend(res.height), detrend(truth)) >= 0.98
    with pytest.raises(cs.CameraSimError, match="line period"):
        sim.line_scan(first, 64, 2, speed_mm_s=1670.0, exposure_s=20e-6)
