"""The planer-surface command: outputs and bad-input handling."""
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from plant_sim.surface_cli import main

pytestmark = pytest.mark.unit

TABLE_3_4 = ["--knives", "4", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000",
             "--vib-um", "4", "--vib-per-rev", "1"]


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_json_fields(capsys):
    code, out, err = _run(capsys, TABLE_3_4 + ["--revs", "2", "--json", "--model", "cat"])
    assert code == 0 and err == ""
    report = json.loads(out)
    assert report["pitch_mm"] == pytest.approx(1.5)
    assert report["ideal_height_um"] == pytest.approx((60 - math.sqrt(3600 - 1.5 ** 2 / 4)) * 1e3)
    assert report["visible_knives"] == [1, 2, 3, 4]
    marks = report["marks"]
    assert len(marks) == 8  # 4 knives x 2 revolutions, all visible
    assert [(m["knife"], m["rev"]) for m in marks] == [(k, r) for r in (1, 2) for k in (1, 2, 3, 4)]
    assert all(set(m) == {"knife", "rev", "x_mm", "width_mm", "height_um"} for m in marks)
    xs = [m["x_mm"] for m in marks]
    assert xs == sorted(xs)
    widths = {m["knife"]: round(m["width_mm"], 2) for m in marks}
    assert widths == {1: 1.18, 2: 1.50, 3: 1.82, 4: 1.50}  # Table 3.4, CAT


def test_json_reports_hidden_knife(capsys):
    code, out, _ = _run(capsys, ["--knives", "4", "--radii-mm", "75,75,75,75", "--feed-mm-s",
                                 "200", "--rpm", "3000", "--vib-um", "13", "--json"])
    assert code == 0
    report = json.loads(out)
    assert report["visible_knives"] == [3]  # knives 2 and 4: slivers on knife 3's flanks
    assert {m["knife"] for m in report["marks"]} == {2, 3, 4}


def test_csv_profile(tmp_path, capsys):
    path = tmp_path / "profile.csv"
    code, out, _ = _run(capsys, TABLE_3_4 + ["--csv", str(path), "--json"])
    assert code == 0
    report = json.loads(out)
    with path.open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["x_mm", "height_um"]
    x = [float(r[0]) for r in rows[1:]]
    h = [float(r[1]) for r in rows[1:]]
    assert len(x) > 50 and all(b > a for a, b in zip(x, x[1:]))
    assert min(h) == pytest.approx(0.0, abs=1e-6) and min(h) >= 0
    # Peak-to-peak: knife 1 cuts 8 um above knife 3 (4 um vibration, once per revolution) and
    # its cusps stand its ECAT mark height (2.76 um, Table 3.4) above that.
    assert max(h) == pytest.approx(6.76 + 4, abs=0.02)
    marks = report["marks"]
    assert x[0] < marks[0]["x_mm"] and x[-1] > marks[-1]["x_mm"]


def test_png_written(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    path = tmp_path / "profile.png"
    code, _, err = _run(capsys, TABLE_3_4 + ["--png", str(path)])
    assert code == 0 and err == ""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_png_figure_has_units_legend_and_knife_labels():
    plt = pytest.importorskip("matplotlib.pyplot")
    from plant_sim.ecat import CuttingParams, simulate_surface
    from plant_sim.surface_cli import profile_figure

    params = CuttingParams((75.0,) * 4, 200, 3000, 13, 1)  # knife 1 hidden
    surface = simulate_surface(params, revs=2)
    fig = profile_figure(surface, params)
    ax = fig.axes[0]
    assert "[mm]" in ax.get_xlabel() and "[\u00b5m]" in ax.get_ylabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    # knife 3 alone leaves marks of its own; 2 and 4 only slivers on its flanks; knife 1 nothing
    assert legend[:3] == ["knife 2 (slivers only)", "knife 3", "knife 4 (slivers only)"]
    assert not any(t.startswith("knife 1") for t in legend)
    labels = [t.get_text() for t in ax.texts]
    assert labels == [f"K{m.knife + 1}" for m in surface.marks]  # thesis numbering
    plt.close(fig)


def test_human_readable_table(capsys):
    code, out, _ = _run(capsys, TABLE_3_4)
    assert code == 0
    assert "pitch 1.5000 mm" in out and "visible knives: 1 2 3 4" in out
    assert "knife  rev       x_mm  width_mm  height_um" in out
    assert "per knife" in out


def test_depth_of_cut_flag(capsys):
    code, out, _ = _run(capsys, TABLE_3_4 + ["--model", "cat", "--depth-of-cut-um", "6", "--json"])
    assert code == 0
    assert json.loads(out)["visible_knives"] == [2, 3, 4]


@pytest.mark.parametrize("argv,flag", [
    (["--knives", "0", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000"], "--knives"),
    (["--knives", "-2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000"], "--knives"),
    (["--knives", "two", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000"], "--knives"),
    (["--knives", "4", "--radii-mm", "60,60,60", "--feed-mm-s", "300", "--rpm", "3000"],
     "--radii-mm"),
    (["--knives", "2", "--radii-mm", "60,-60", "--feed-mm-s", "300", "--rpm", "3000"],
     "--radii-mm (radius 2)"),
    (["--knives", "2", "--radii-mm", "60,nan", "--feed-mm-s", "300", "--rpm", "3000"],
     "--radii-mm (radius 2)"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "0", "--rpm", "3000"], "--feed-mm-s"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "-300", "--rpm", "3000"], "--feed-mm-s"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "nan", "--rpm", "3000"], "--feed-mm-s"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "0"], "--rpm"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "NaN"], "--rpm"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "inf"], "--rpm"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000",
      "--vib-um", "nan"], "--vib-um"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000",
      "--vib-per-rev", "0"], "--vib-per-rev"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000",
      "--revs", "0"], "--revs"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000",
      "--depth-of-cut-um", "-5"], "--depth-of-cut-um"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300", "--rpm", "3000",
      "--model", "spline"], "--model"),
    (["--knives", "2", "--radii-mm", "60", "--feed-mm-s", "300"], "--rpm"),
])
def test_bad_input_exits_2_with_one_line(argv, flag, capsys):
    code, out, err = _run(capsys, argv)
    assert code == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("planer-surface: error: ") and flag in lines[0]
    assert "Traceback" not in err


def test_bad_input_from_the_process_has_no_traceback():
    src = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-m", "plant_sim.surface_cli", "--knives", "3",
                           "--radii-mm", "60,60", "--feed-mm-s", "300", "--rpm", "3000"],
                          capture_output=True, text=True, cwd=src,
                          env={"PYTHONPATH": f"{src}:{src.parent / 'planer_tools'}", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("planer-surface: error: --radii-mm: got 2 radii for "
                                   "--knives 3; expected 1 radius or 3 comma-separated radii "
                                   "in mm")
    assert proc.stdout == ""


def test_unwritable_output_is_reported_not_raised(tmp_path, capsys):
    code, _, err = _run(capsys, TABLE_3_4 + ["--csv", str(tmp_path / "missing" / "p.csv")])
    assert code == 2 and len(err.splitlines()) == 1 and "missing does not exist" in err   # bad input: before the run
