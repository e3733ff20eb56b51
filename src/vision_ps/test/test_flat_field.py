"""Flat-field calibration (flat_field, planer-flat) and its refusals in planer-ps and the pair pipeline."""
import json
import math

import cv2
import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import flat_field as ff
from vision_ps import ps_cli, sample_frames
from vision_ps.flat_sim import target_frames
from vision_ps.near_light import format_positions, positions_at_distance
from vision_ps.pair_pipeline import Frame, PairPipeline, PipelineConfig

pytestmark = pytest.mark.unit

NEAR = positions_at_distance(300.0, 80.0, (0.0, 180.0, 150.0))
NEAR_TEXT = format_positions(NEAR)


def _stack(n=4, shape=(32, 64), level=2000, dtype=np.uint16, seed=0):
    rng = np.random.default_rng(seed)
    return [np.clip(rng.normal(level, 20, shape), 0, 4000).astype(dtype) for _ in range(n)]


def _flat(light=0, shape=(32, 64), exposure_s=1e-3, positions=NEAR_TEXT, dtype=np.uint16):
    return ff.calibrate(_stack(shape=shape, dtype=dtype, level=2000 if dtype == np.uint16 else 120), light,
                        exposure_s, 0.0, positions)


def test_a_flat_is_the_mean_of_its_frames_with_their_noise():
    frames = _stack(n=8)
    flat = ff.calibrate(frames, 1, 1e-3, 6.0, NEAR_TEXT)
    np.testing.assert_allclose(flat.mean_dn, np.mean(frames, axis=0), rtol=1e-6)
    rep = flat.report()
    assert rep["frames"] == 8 and rep["bits"] == 12 and rep["light_index"] == 1
    assert rep["noise_dn_per_frame"] == pytest.approx(20.0, rel=0.1)              # the stack's own noise
    assert rep["noise_dn_of_mean"] == pytest.approx(rep["noise_dn_per_frame"] / math.sqrt(8), rel=1e-3)


@pytest.mark.parametrize("frames, words", [
    (lambda: _stack(n=1), "at least 2"),
    (lambda: _stack(n=2) + [np.zeros((16, 64), np.uint16)], "frame 3 is uint16 64 x 16 px; expected uint16 64 x 32"),
    (lambda: [np.full((32, 64), 255, np.uint8)] * 3, "pixels at full scale 255"),
    (lambda: [np.zeros((32, 64), np.uint8)] * 3, "dark in every frame"),
    (lambda: [np.zeros((32, 64), np.float32)] * 3, "expected 8- or 16-bit"),
])
def test_calibration_refuses_stacks_that_make_no_flat(frames, words):
    with pytest.raises(ff.FlatError, match=words):
        ff.calibrate(frames(), 0, 1e-3)


def test_a_saved_flat_loads_back_and_other_files_are_refused(tmp_path):
    flat = _flat()
    ff.save_flat(str(tmp_path / "f.npz"), flat)
    back = ff.load_flat(str(tmp_path / "f.npz"))
    assert back.report() == flat.report() and np.array_equal(back.mean_dn, flat.mean_dn)
    with pytest.raises(ff.FlatError, match="no such file"):
        ff.load_flat(str(tmp_path / "missing.npz"), "--flat1")
    (tmp_path / "junk.npz").write_bytes(b"not a flat")
    with pytest.raises(ff.FlatError, match="--flat1 .*junk.npz: not a flat file"):
        ff.load_flat(str(tmp_path / "junk.npz"), "--flat1")
    np.savez(tmp_path / "other.npz", a=np.ones(3))
    with pytest.raises(ff.FlatError, match="not a flat file"):
        ff.load_flat(str(tmp_path / "other.npz"))


@pytest.mark.parametrize("kwargs, words", [
    ({"shape": (64, 64)}, "64 x 32 px; expected 64 x 64 px like the frames"),
    ({"bits": 8}, "taken with 12-bit frames; expected 8-bit"),
    ({"light_index": 1}, "taken under light 0; expected light 1"),
    ({"exposure_s": 2e-3}, "exposure of 1000 us; expected the frames' 2000 us"),
    ({"gain_db": 6.0}, "0 dB gain; expected the frames' 6 dB"),
    ({"light_positions": None}, "expected 'collimated' as configured"),
    ({"light_positions": positions_at_distance(320.0, 80.0, (0.0, 180.0))}, "a light moved, retake the flats"),
])
def test_a_flat_that_does_not_belong_to_the_frames_is_refused_in_one_line(kwargs, words):
    args = dict(shape=(32, 64), bits=12, light_index=0, exposure_s=1e-3, gain_db=0.0, light_positions=NEAR)
    args.update(kwargs)
    with pytest.raises(ff.FlatError, match=words) as err:
        ff.check_flat(_flat(), "--flat1 f.npz", **args)
    assert "\n" not in str(err.value) and str(err.value).startswith("--flat1 f.npz: ")
    ff.check_flat(_flat(), "ok", shape=(32, 64), bits=12, light_index=0, exposure_s=1.005e-3, gain_db=0.0,
                  light_positions=NEAR)                                           # within the tolerances


def test_planer_flat_writes_the_flat_and_reports_its_noise(tmp_path, capsys):
    paths = []
    for k, img in enumerate(_stack(n=3)):
        paths.append(str(tmp_path / f"t{k}.png"))
        cv2.imwrite(paths[-1], img)
    out = tmp_path / "flat1.npz"
    assert ff.main(paths + ["--light", "0", "--exposure-us", "1000", "--light-positions-mm", NEAR_TEXT,
                            "--out", str(out)]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["frames"] == 3 and rep["noise_rel_of_mean"] > 0 and ff.load_flat(str(out)).light_index == 0
    cv2.imwrite(str(tmp_path / "sat.png"), np.full((32, 64), 4095, np.uint16) | np.eye(32, 64, dtype=np.uint16))
    assert ff.main([str(tmp_path / "sat.png")] * 2 + ["--light", "0", "--exposure-us", "1000", "--out",
                                                     str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("planer-flat: ") and "full scale" in err and err.count("\n") == 1


@pytest.fixture(scope="module")
def near_frames(tmp_path_factory):
    out = tmp_path_factory.mktemp("near")
    command, _ = sample_frames.write_frames(out, frames=2, knives=4, light_distance_mm=300.0, flat_frames=8)
    return out, command.split()[1:]


def _ps(argv, capsys):
    code = ps_cli.main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _without(argv, *flags):
    out, skip = [], 0
    for a in argv:
        if skip:
            skip -= 1
        elif a in flags:
            skip = 1
        else:
            out.append(a)
    return out


def test_planer_ps_on_near_light_frames_with_flats_meets_the_bars(near_frames, capsys):
    out, argv = near_frames
    code, stdout, err = _ps([a.strip("'") for a in argv], capsys)
    assert code == 0, err
    res = json.loads(stdout)
    assert res["flats"] and res["warnings"] == [] and res["lights"] != "collimated"
    cmp = sample_frames.compare_with_truth(out, res)
    assert cmp["profile_corr"] >= 0.99 and cmp["runout_worst_um"] <= 0.1


def test_planer_ps_refuses_flats_that_do_not_belong_in_one_line(near_frames, capsys, tmp_path):
    out, argv = near_frames
    argv = [a.strip("'") for a in argv]
    base = _without(argv, "--flat1", "--flat2", "--exposure-us", "--gain-db")
    small = tmp_path / "small.npz"
    ff.save_flat(str(small), _flat(shape=(32, 64)))
    for extra, words in (
            (["--flat1", str(out / "flat1.npz")], "--flat1/--flat2: one given without the other"),
            (["--flat1", str(out / "flat1.npz"), "--flat2", str(out / "flat2.npz")], "without --exposure-us"),
            (["--flat1", str(out / "flat2.npz"), "--flat2", str(out / "flat1.npz"), "--exposure-us", "1000"],
             "taken under light 1; expected light 0"),
            (["--flat1", str(small), "--flat2", str(out / "flat2.npz"), "--exposure-us", "1000"],
             "64 x 32 px; expected 1292 x 256 px"),
            (["--flat1", str(out / "flat1.npz"), "--flat2", str(out / "flat2.npz"), "--exposure-us", "500"],
             "expected the frames' 500 us"),
            (["--exposure-us", "1000"], "--exposure-us/--gain-db: given without --flat1/--flat2")):
        code, stdout, err = _ps(base + extra, capsys)
        assert code == 2 and stdout == "" and words in err and err.count("\n") == 1, (extra, err)
    twelve = tmp_path / "twelve.npz"                       # sample_frames' frames are 8-bit PNGs
    ff.save_flat(str(twelve), _flat(shape=(256, 1292)))
    code, _, err = _ps(base + ["--flat1", str(twelve), "--flat2", str(out / "flat2.npz"), "--exposure-us", "1000"],
                       capsys)
    assert code == 2 and "taken with 12-bit frames; expected 8-bit" in err


def test_planer_ps_warns_for_near_lights_without_flats(near_frames, capsys):
    _, argv = near_frames
    base = _without([a.strip("'") for a in argv], "--flat1", "--flat2", "--exposure-us", "--gain-db")
    code, stdout, err = _ps(base, capsys)
    assert code == 0, err
    res = json.loads(stdout)
    assert not res["flats"] and len(res["warnings"]) == 1 and "without flats" in res["warnings"][0]
    code, _, err = _ps(base + ["--light-positions-mm", "1,2,3"], capsys)
    assert code == 2 and "expected one per light" in err


def _pipeline_flats(tmp_path, shape=(64, 256), exposure_s=1e-3):
    cam = cs.CameraConfig(width_px=shape[1], height_px=shape[0], bits=12).validate()
    lights = cs.LightConfig(positions_mm=NEAR)
    paths = []
    for k in (0, 1):
        flat = ff.calibrate(target_frames(cam, lights, k, 3, exposure_s=exposure_s, gain_db=None, camera_seed=1), k,
                            exposure_s, math.nan, NEAR_TEXT)
        paths.append(str(tmp_path / f"flat{k + 1}.npz"))
        ff.save_flat(paths[-1], flat)
    return paths


def test_the_pipeline_refuses_mismatched_flats_when_made_and_skips_pairs_of_another_exposure(tmp_path):
    f1, f2 = _pipeline_flats(tmp_path)
    cfg = dict(width_px=256, height_px=64, light_positions_mm=NEAR_TEXT, px_per_count=0.25)
    with pytest.raises(ValueError, match="parameters flat1/flat2: one given without the other"):
        PairPipeline(PipelineConfig(**cfg, flat1=f1))
    with pytest.raises(ValueError, match="parameter flat1 = .*: 256 x 64 px; expected 256 x 128 px"):
        PairPipeline(PipelineConfig(**{**cfg, "height_px": 128}, flat1=f1, flat2=f2))
    with pytest.raises(ValueError, match="parameter flat1 = .*taken under light 1; expected light 0"):
        PairPipeline(PipelineConfig(**cfg, flat1=f2, flat2=f1))
    with pytest.raises(ValueError, match="a light moved"):
        PairPipeline(PipelineConfig(**{**cfg, "light_positions_mm": format_positions(
            positions_at_distance(330.0, 80.0, (0.0, 180.0)))}, flat1=f1, flat2=f2))
    with pytest.raises(ValueError, match="parameter light_positions_mm"):
        PairPipeline(PipelineConfig(**{**cfg, "light_positions_mm": "1,2"}))
    core = PairPipeline(PipelineConfig(**cfg, flat1=f1, flat2=f2))
    assert core.lights_warning == "" and core.flats is not None
    assert "without flats" in PairPipeline(PipelineConfig(**cfg)).lights_warning
    rng = np.random.default_rng(0)
    for i, light in enumerate((0, 1)):
        img = rng.integers(800, 1200, (64, 256)).astype(np.uint16)
        core.add_frame(Frame(img, i, light, 100 * i, 24.85, 2e-3))            # the flats are 1 ms
    assert core.skipped["flat_mismatch"] == 1 and "expected the frames' 2000 us" in core.last_skip
