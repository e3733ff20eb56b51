"""planer-diagnose: JSON shape, PNG, and one stderr line + exit 2 for every bad input."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from plant_sim import ecat

from defect_analysis.diagnose_cli import main

pytestmark = pytest.mark.unit

ARGS = ["--knives", "4", "--rpm", "3000", "--feed-mm-s", "600"]


def _csv(path, revs=5, vib_um=3.0):
    s = ecat.simulate_surface(ecat.CuttingParams((75.0,) * 4, 600, 3000, vib_um, 1.0), revs=revs)
    x, z = ecat.resample_uniform(s, 0.01, exact=False)
    z = z + np.random.default_rng(0).normal(0, 0.3, z.size)
    path.write_text("x_mm,height_um\n" + "".join(f"{a:.5f},{b:.5f}\n" for a, b in zip(x, z)))
    return path


def test_json_shape(tmp_path, capsys):
    rc = main([str(_csv(tmp_path / "p.csv")), *ARGS, "--radius-mm", "75", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["vibration"]["class"] == "once_per_rev"
    assert set(out["vibration"]) == {"class", "per_rev", "amplitude_um"}
    assert isinstance(out["vibration"]["per_rev"], float) and abs(out["vibration"]["per_rev"] - 1) < 0.15
    assert abs(out["vibration"]["amplitude_um"] - 3.0) < 0.6
    assert np.array(out["pca"]).shape == (3, 3)
    assert len(out["runouts_um"]) == 4 and isinstance(out["notes"], list)
    assert out["vibration"]["class"] in ("none", "once_per_rev", "twice_per_rev", "once_per_two_revs")


def test_text_output_and_png(tmp_path, capsys):
    png = tmp_path / "out.png"
    rc = main([str(_csv(tmp_path / "p.csv")), *ARGS, "--png", str(png)])
    text = capsys.readouterr().out
    assert rc == 0 and "vibration: once_per_rev" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def _bad(tmp_path, name, content):
    p = tmp_path / name
    p.write_text(content)
    return p


BAD = {
    "header": lambda t: ([str(_bad(t, "h.csv", "x,y\n0,1\n"))] + ARGS, "h.csv:1"),
    "non-numeric": lambda t: ([str(_bad(t, "n.csv", "x_mm,height_um\n0,1\n0.01,abc\n"))] + ARGS, "n.csv:3"),
    "fields": lambda t: ([str(_bad(t, "f.csv", "x_mm,height_um\n0,1,2\n"))] + ARGS, "f.csv:2"),
    "nan": lambda t: ([str(_bad(t, "nan.csv", "x_mm,height_um\n0,1\n0.01,nan\n"))] + ARGS, "nan.csv:3"),
    "not increasing": lambda t: ([str(_bad(t, "d.csv", "x_mm,height_um\n0,1\n0.02,1\n0.01,1\n"))] + ARGS, "d.csv:4"),
    "missing file": lambda t: ([str(t / "nope.csv")] + ARGS, "nope.csv"),
    "empty": lambda t: ([str(_bad(t, "e.csv", ""))] + ARGS, "e.csv"),
    "too short": lambda t: ([str(_csv(t / "s.csv", revs=1))] + ARGS, "revolutions"),
    "knives 0": lambda t: ([str(_csv(t / "k.csv")), "--knives", "0", "--rpm", "3000", "--feed-mm-s", "600"], "knives"),
    "negative rpm": lambda t: ([str(_csv(t / "r.csv")), "--knives", "4", "--rpm", "-3000", "--feed-mm-s", "600"],
                               "rpm"),
    "pitch vs radius": lambda t: ([str(_csv(t / "q.csv")), *ARGS, "--radius-mm", "4"], "pitch"),
    "knives not int": lambda t: ([str(_csv(t / "i.csv")), "--knives", "2.5", "--rpm", "3000", "--feed-mm-s", "600"],
                                 "--knives"),
    "missing option": lambda t: ([str(_csv(t / "m.csv")), "--knives", "4"], "required"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_one_line_exit_2(tmp_path, capsys, case):
    argv, where = BAD[case](tmp_path)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("planer-diagnose: ") and where in lines[0] and "Traceback" not in err


@pytest.mark.scenario
def test_module_entry_point_no_traceback(tmp_path):
    env = dict(os.environ)
    src = Path(__file__).resolve().parents[2]
    env["PYTHONPATH"] = os.pathsep.join([str(src / "plant_sim"), str(src / "defect_analysis"),
                                         env.get("PYTHONPATH", "")])
    bad = _bad(tmp_path, "b.csv", "x_mm,height_um\n0,zz\n")
    proc = subprocess.run([sys.executable, "-m", "defect_analysis.diagnose_cli", str(bad), *ARGS],
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr and proc.stdout == ""
