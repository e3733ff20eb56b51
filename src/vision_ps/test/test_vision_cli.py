"""planer-ps on simulated frames written to files."""
import json

import cv2
import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import ps_equations as pse
from vision_ps.integration import detrend
from vision_ps.ps_cli import main

pytestmark = pytest.mark.unit

SPEED = 50.0


@pytest.fixture(scope="module")
def frames(sims, tmp_path_factory):
    """Three frames of a moving oak sample (lights 0, 180, 150 deg) as 8-bit PNG and 16-bit TIFF."""
    cam, scene, surf, x, h = sims.rig("oak", (60.0, 60.003), 200.0, 3000.0, 256, seed=4)
    sim = cs.CameraSim(scene, cam, seed=4)
    step = cs.trigger_step_counts(SPEED, cam)
    e1 = int(35 / cam.mm_per_count)
    shots = [sim.frame(e1 + k * step, k, speed_mm_s=SPEED) for k in range(3)]
    d = tmp_path_factory.mktemp("frames")
    paths = []
    for k, f in enumerate(shots):
        p = d / f"f{k + 1}.png"
        cv2.imwrite(str(p), f.image)
        paths.append(str(p))
        cv2.imwrite(str(d / f"f{k + 1}.tif"), f.image.astype(np.uint16) * 16)
    return dict(cam=cam, sim=sim, shots=shots, step=step, paths=paths, dir=d, surf=surf, x=x, h=h)


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _base(fr):
    return ["--image1", fr["paths"][0], "--image2", fr["paths"][1],
            "--px-per-mm", str(fr["cam"].px_per_mm), "--shift-counts", str(fr["step"])]


def test_json_fields_and_csv_content(capsys, frames, tmp_path):
    csv = tmp_path / "p.csv"
    png = tmp_path / "p.png"
    code, out, err = _run(capsys, _base(frames) + ["--image3", frames["paths"][2], "--radius-mm", "60",
                                                    "--cut-feed-mm-s", "200", "--rpm", "3000",
                                                    "--json", "--csv", str(csv), "--png", str(png)])
    assert code == 0 and err == ""
    d = json.loads(out)
    assert d["height_units"] == "um"
    assert d["shift_px"] == pytest.approx(frames["step"] * 0.2425, abs=1e-3)
    marks = d["marks"]
    assert len(marks) >= 15 and {"x_mm", "width_mm", "height_um"} <= set(marks[0])
    truth = frames["surf"].marks
    assert np.mean([m["width_mm"] for m in marks]) == pytest.approx(2.0, abs=0.02)
    assert max(m["height_um"] for m in marks) == pytest.approx(truth.height_um.max(), rel=0.1)
    assert min(m["height_um"] for m in marks) == pytest.approx(truth.height_um.min(), rel=0.1)
    assert d["width_sd_mm"] == pytest.approx(np.std(truth.width_mm), abs=0.03)
    assert d["rmax_um"] > 0 and d["rmax"] == d["rmax_um"]
    assert d["albedo_sd"] == pytest.approx(0.2723, rel=0.08)  # oak's Table 4.1 calibration
    curve = {c["mismatch_px"]: c["corr"] for c in d["mismatch_corr"]}
    assert curve[1.0] > curve[8.0] > curve[15.0]
    # CSV: x from image 1's column 0, every column seen in both images, heights in um.
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert csv.read_text().splitlines()[0] == "x_mm,height_um"
    cam = frames["cam"]
    width = cam.width_px
    assert data.shape[0] == d["samples"] == int(np.floor(width - 1 - d["shift_px"])) + 1
    np.testing.assert_allclose(data[:, 0], np.arange(data.shape[0]) / cam.px_per_mm, atol=1e-5)
    sim, first = frames["sim"], frames["shots"][0]
    true_h = np.interp(sim.workpiece_x_mm(data[:, 0], first.table_mm), frames["x"], frames["h"])
    assert pse.correlation(detrend(data[:, 1]), detrend(true_h)) > 0.99
    assert data[:, 1].min() == pytest.approx(0.0, abs=1e-9)
    assert np.ptp(data[:, 1]) == pytest.approx(np.ptp(true_h), rel=0.1)
    assert png.stat().st_size > 10000


def test_normalised_without_radius_and_16_bit_tiff(capsys, frames, tmp_path):
    csv = tmp_path / "n.csv"
    tifs = [str(frames["dir"] / f"f{k}.tif") for k in (1, 2)]
    code, out, err = _run(capsys, ["--image1", tifs[0], "--image2", tifs[1], "--px-per-mm",
                                   str(frames["cam"].px_per_mm), "--shift-px",
                                   str(frames["step"] * 0.2425), "--azimuths-deg", "0,180",
                                   "--json", "--csv", str(csv)])
    assert code == 0, err
    d = json.loads(out)
    assert d["height_units"] == "normalised" and d["rmax_um"] is None and d["rmax"] == 2.0
    assert "albedo_sd" not in d and "height" in d["marks"][0]
    assert csv.read_text().splitlines()[0] == "x_mm,height_normalised"
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data[:, 1].min() == pytest.approx(-1) and data[:, 1].max() == pytest.approx(1)


def test_human_output(capsys, frames):
    code, out, err = _run(capsys, _base(frames))
    assert code == 0 and "marks:" in out and "mismatch" in out


@pytest.mark.parametrize("change,needle", [
    (lambda a, fr: a.__setitem__(1, "/nonexistent/x.png"), "cannot read"),
    (lambda a, fr: a.__setitem__(3, str(fr["dir"] / "small.png")), "expected 1292 x 256"),
    (lambda a, fr: a.__setitem__(3, str(fr["dir"] / "color.png")), "single-channel"),
    (lambda a, fr: a.__setitem__(7, "6000"), "larger than the 1292-px image"),
    (lambda a, fr: a.extend(["--azimuths-deg", "0,x"]), "comma-separated"),
    (lambda a, fr: a.extend(["--azimuths-deg", "90,270"]), "cos"),
    (lambda a, fr: a.__setitem__(5, "-3"), "--px-per-mm"),
    (lambda a, fr: a.extend(["--shift-px", "3"]), "not allowed with"),
    (lambda a, fr: a.extend(["--csv", "/nonexistent/dir/o.csv"]), "--csv"),
    (lambda a, fr: a.extend(["--radius-mm", "0"]), "--radius-mm"),
    (lambda a, fr: a.extend(["--image3", fr["paths"][2], "--azimuths-deg", "0,180"]), "three azimuths"),
    (lambda a, fr: [a.pop(0), a.pop(0)], "--image1"),
    (lambda a, fr: a.__setitem__(3, str(fr["dir"] / "black.png")), "every pixel is 0"),
    (lambda a, fr: a.__setitem__(3, str(fr["dir"] / "burnt.png")), "of the columns keep fewer than 25 %"),
    (lambda a, fr: a.__setitem__(3, a[1]), "the same pixels as --image1"),
    (lambda a, fr: a.extend(["--png", str(fr["dir"] / "plot.jpg")]), "ending in .png"),
    (lambda a, fr: a.extend(["--shift3-px", "80"]), "without --image3"),
    (lambda a, fr: a.extend(["--radius-mm", "60", "--rpm", "3000"]), "one given without the other"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, frames, change, needle):
    d = frames["dir"]
    cv2.imwrite(str(d / "small.png"), np.random.default_rng(0).integers(10, 200, (100, 120)).astype(np.uint8))
    cv2.imwrite(str(d / "black.png"), np.zeros((256, 1292), np.uint8))
    burnt = cv2.imread(frames["paths"][1], cv2.IMREAD_UNCHANGED)
    burnt[:, :200] = 255                                          # 15 % of the frame clipped
    cv2.imwrite(str(d / "burnt.png"), burnt)
    cv2.imwrite(str(d / "color.png"), np.zeros((256, 1292, 3), np.uint8))
    argv = _base(frames)
    change(argv, frames)
    code, out, err = _run(capsys, argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("planer-ps: "), err
    assert needle in lines[0]
    assert "Traceback" not in err and out == ""


def test_sample_frames_command_writes_what_planer_ps_reconstructs(tmp_path, capsys):
    """python -m vision_ps.sample_frames: frames + encoders.csv + truth.csv, and the planer-ps command it
    prints measures the one-knife 2 mm marks (widths within 0.05 mm, heights within 10 % of p^2/8R)."""
    import shlex
    from vision_ps import sample_frames
    assert sample_frames.main([str(tmp_path), "--rows", "128"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert (tmp_path / "frame2.png").is_file() and (tmp_path / "truth.csv").read_text().startswith("x_mm,height_um")
    assert (tmp_path / "encoders.csv").read_text().splitlines()[1].startswith("frame0.png,")
    argv = shlex.split(printed[1])
    assert argv[0] == "planer-ps" and main(argv[1:]) == 0
    d = json.loads(capsys.readouterr().out)
    widths = np.array([m["width_mm"] for m in d["marks"]])
    heights = np.array([m["height_um"] for m in d["marks"]])
    assert d["height_units"] == "um" and len(widths) >= 20
    np.testing.assert_allclose(widths, 2.0, atol=0.05)
    np.testing.assert_allclose(heights, 2.0 ** 2 / (8 * 60.0) * 1e3, rtol=0.10)   # eq. 3.2
    assert sample_frames.main([str(tmp_path), "--frames", "1"]) == 2
    assert "--frames 1: expected >= 2" in capsys.readouterr().err
