"""The camera-choosing study: refused points with their reason, errors measured against the cut, the plot."""
import contextlib
import io
import json

import cv2
import numpy as np
import pytest

from vision_ps import speed_study

pytestmark = pytest.mark.unit


def _linear_residual(z):
    t = np.arange(z.size, dtype=float)
    return z - np.polyval(np.polyfit(t, z, 1), t)


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """2 set-ups x 2 speeds, one seed, through the command line."""
    tmp = tmp_path_factory.mktemp("study")
    png, frames = tmp / "study.png", tmp / "frames"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = speed_study.main(["--out-png", str(png), "--json", "--seeds", "1", "--quiet",
                               "--setups", "thesis-30fps,roi72-140fps", "--speeds-mm-s", "1670,50",
                               "--keep-frames", str(frames)])
    assert rc == 0
    return json.loads(buf.getvalue()), png, frames


@pytest.mark.scenario
def test_the_grid_is_every_setup_at_every_speed(small_study):
    doc, _, _ = small_study
    assert doc["speeds_mm_s"] == [50.0, 1670.0] and list(doc["setups"]) == ["thesis-30fps", "roi72-140fps"]
    assert [(p["setup"], p["speed_mm_s"]) for p in doc["points"]] == [
        ("thesis-30fps", 50.0), ("thesis-30fps", 1670.0), ("roi72-140fps", 50.0), ("roi72-140fps", 1670.0)]
    assert doc["setups"]["roi72-140fps"]["max_fps_at_rows"] >= 140.0


def test_a_refused_point_carries_the_checks_reason(small_study):
    doc, _, frames = small_study
    p = doc["points"][1]
    assert p["status"] == "refused" and "width_error_max_mm" not in p
    # 30 fps at 1.67 m/s: frames 55.7 mm apart, more than the 52 mm field; 1 ms of light blurs 1.67 mm
    assert p["spacing_mm"] == pytest.approx(1670.0 / 30.0, abs=1e-3) and p["common_px"] == 0
    assert "0 common columns" in p["reason"] and "motion blur 1670 um" in p["reason"]
    assert "try >= 33 fps" in p["reason"]
    assert not (frames / "thesis-30fps_1670mm_s").exists()           # nothing simulated for it


def test_errors_and_correlations_are_measured_against_the_truth(small_study):
    doc, _, frames = small_study
    measured = [p for p in doc["points"] if p["status"] == "measured"]
    assert [(p["setup"], p["speed_mm_s"]) for p in measured] == [("thesis-30fps", 50.0), ("roi72-140fps", 50.0),
                                                                ("roi72-140fps", 1670.0)]
    for p in measured:
        (run,) = p["runs"]
        widths = np.array(run["mark_widths_mm"])
        assert widths.size >= 10
        assert p["width_error_max_mm"] == pytest.approx(np.max(np.abs(widths - 2.0)), abs=1e-4)
        # the correlation again, from the files: image x -> workpiece x as registration maps it
        d = frames / f"{p['setup']}_{p['speed_mm_s']:g}mm_s" / "seed1"
        meta = json.loads((d / "setup.json").read_text())
        truth = np.loadtxt(d / "truth.csv", delimiter=",", skiprows=1)
        prof = np.loadtxt(d / "profile.csv", delimiter=",", skiprows=1)
        f0 = meta["frames"][0]
        xw = f0["table_mm"] - meta["view_offset_mm"] - (prof[:, 0] - meta["principal_x_px"] / meta["px_per_mm"])
        z = _linear_residual(prof[:, 1])
        corr = np.corrcoef(z, _linear_residual(np.interp(xw, truth[:, 0], truth[:, 1])))[0, 1]
        assert p["profile_corr"] == pytest.approx(corr, abs=1e-4)
        # half a pitch off, the same profile anti-correlates: the number measures the match with the cut
        off = np.corrcoef(z, _linear_residual(np.interp(xw + 1.0, truth[:, 0], truth[:, 1])))[0, 1]
        assert off < 0.5 < p["profile_corr"]
        assert p["meets_aim"] == (p["width_error_max_mm"] <= 0.05 and p["profile_corr"] >= 0.98)
    assert doc["fastest_meeting_aim_mm_s"]["thesis-30fps"] in (None, 50.0)


def test_the_plot_is_written(small_study):
    _, png, _ = small_study
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 400 and img.shape[1] > 600


@pytest.mark.parametrize("argv,words", [
    (["--setups", "thesis-30fps,nope"], "unknown nope; expected names from thesis-30fps"),
    (["--speeds-mm-s", "50,6000"], "expected speeds 0 < v <= 5000"),
    (["--speeds-mm-s", "fast"], "expected comma-separated numbers"),
    (["--seeds", "0"], "--seeds 0: expected 1..20"),
])
def test_bad_input_is_one_line(argv, words, tmp_path, capsys):
    assert speed_study.main(["--out-png", str(tmp_path / "a.png")] + argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
    assert not (tmp_path / "a.png").exists()
    assert speed_study.main(["--out-png", str(tmp_path / "a.txt")]) == 2
    assert "expected a file name ending in .png" in capsys.readouterr().err
