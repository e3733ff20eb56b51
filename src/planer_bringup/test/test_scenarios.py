"""Must-show results of chapters 7/8 on the simulated machine, measured from ground truth.

Bars: the thesis' own tables (Table 8.2, 8.3, 8.5 and section 7.5.1).  The goals (1 %, 95 %,
98 %) are guarded a little below the values this controller reaches with seed 0 so that a
regression shows, without asserting timing or a single lucky number.
"""
import json
from dataclasses import replace

import pytest

from planer_tools.thesis_reference import load_tables
from planer_bringup import machine_cli, machine_output
from planer_bringup.scenarios import (preset_controller_config, run_chapter7, run_imbalance, run_tracking,
                                       run_tracking_imbalance)

pytestmark = pytest.mark.scenario

_TABLES = load_tables()


def _column(table: str, column: str) -> dict:
    t = _TABLES[table]
    i = t["columns"].index(column)
    return {int(row[0]): float(row[i]) for row in t["rows"]}


TABLE_8_2 = _column("table_8_2_tracking_error_pct", "avg")              # average error %
TABLE_8_3 = _column("table_8_3_vibration", "reduction_pct")             # vibration reduction %
TABLE_8_5 = _column("table_8_5_tracking_with_imbalance", "efficiency")  # efficiency %


@pytest.mark.parametrize("rpm", sorted(TABLE_8_2))
def test_tracking_table_8_2(rig_identification, rpm):
    out = run_tracking(rpm, "rig", 0, rig_identification)
    assert out["revolutions_measured"] >= 15
    assert out["average_error_pct"] <= TABLE_8_2[rpm]
    assert out["average_error_pct"] < 1.25                      # goal: under 1 %
    assert out["efficiency_pct"] == pytest.approx(100.0 - out["average_error_pct"])
    assert len(out["pulses"]) == 3 and all(p["error_pct"] < 2.5 for p in out["pulses"])
    assert out["saturation_count"] == 0


@pytest.mark.parametrize("rpm", sorted(TABLE_8_3))
def test_imbalance_table_8_3(rig_identification, rpm):
    out = run_imbalance(rpm, "rig", 0, rig_identification)
    assert out["reduction_pct"] >= TABLE_8_3[rpm]
    assert out["reduction_pct"] >= 94.0                          # goal: 95 %
    # what the thesis' own schemes do on the same plant (reported in the JSON)
    assert out["hybrid_feedforward_reduction_pct"] > out["feedback_only_reduction_pct"]
    # the online imbalance estimate sees the uncontrolled-equivalent vibration
    assert out["status_imbalance_amplitude_um"] == pytest.approx(out["uncontrolled_first_harmonic_um"], rel=0.15)


@pytest.mark.parametrize("rpm", sorted(TABLE_8_5))
def test_tracking_with_imbalance_table_8_5(rig_identification, rpm):
    out = run_tracking_imbalance(rpm, "rig", 0, rig_identification)
    assert out["efficiency_pct"] >= TABLE_8_5[rpm]
    assert out["efficiency_pct"] >= 97.5                         # goal: 98 %


def test_the_1_26_ratio_is_applied_and_the_error_is_measured_at_the_cutterhead(rig_identification):
    cfg = replace(preset_controller_config("rig"), cutterhead_ratio=1.0)   # a controller ignoring Table 6.1
    out = run_tracking(3000, "rig", 0, rig_identification, cfg)
    assert out["average_error_pct"] == pytest.approx(26.0, abs=3.0)     # knives see 1.26 x the front bearing


def test_deterministic_for_a_seed(rig_identification):
    a = run_tracking(5000, "rig", 3, rig_identification)
    b = run_tracking(5000, "rig", 3, rig_identification)
    assert a["average_error_pct"] == b["average_error_pct"]


def test_chapter_7_findings_on_appendix_b():
    out = run_chapter7("appendix-b", 0)
    # Figure 7.8 vs 7.9: integral action removes the steady-state error
    assert abs(out["without_integral"]["steady_state_error_pct"]) > 5.0
    assert abs(out["with_integral"]["steady_state_error_pct"]) < 1.0
    # Figures 7.10/7.11: unknown 3 um vibration -> about 1 um by feedback, less with feedforward
    v = out["vibration"]
    assert v["uncontrolled_front_bearing_um"] == pytest.approx(3.0, rel=0.1)
    assert v["feedback_only_front_bearing_um"] <= 1.2
    assert v["feedforward_front_bearing_um"] < v["feedback_only_front_bearing_um"]
    assert v["learning_front_bearing_um"] < v["feedforward_front_bearing_um"]


def test_cli_json(capsys):
    assert machine_cli.main(["tracking", "--rpm", "5000", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "tracking" and doc["rpm"] == 5000
    assert {"average_error_pct", "efficiency_pct", "pulses"} <= set(doc)
    assert all("error_pct" in p for p in doc["pulses"])
    assert doc["identification"]["order"] in (2, 4, 6) and doc["thesis"]["table"] == "8.2"
    assert doc["thesis"]["average_error_pct"] == TABLE_8_2[5000]
    # the --png title names the JSON's two errors with their values; eq. 8.2 is the width SD elsewhere
    title = machine_output.tracking_title("tracking", doc)
    assert f"average error {doc['average_error_pct']:.2f} % (Table 8.2" in title
    assert f"absolute error {doc['average_error_absolute_pct']:.2f} %" in title and "eq. 8.2" not in title


def test_cli_png(tmp_path, capsys):
    png = tmp_path / "run.png"
    assert machine_cli.main(["imbalance", "--rpm", "4000", "--png", str(png), "--quiet"]) == 0
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    summary = capsys.readouterr().out
    assert summary.startswith("imbalance 4000 rpm (rig): uncontrolled ") and summary.count("\n") == 1
    assert "controlled" in summary and "%)" in summary


@pytest.mark.parametrize("argv", [["bogus"], ["tracking", "--rpm", "abc"], ["tracking", "--rpm", "100"],
                                  ["tracking", "--preset", "hynek"], ["tracking", "--seed", "-1"],
                                  ["chapter7", "--rpm", "3000"], ["tracking", "--all-speeds", "--rpm", "3000"],
                                  ["imbalance", "--rpm", "nan"], [],
                                  ["tracking", "--png", "/nonexistent-dir/x.png"]])
def test_cli_bad_flags_one_line_exit_2(argv, capsys):
    assert machine_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("planer-machine: ") and "Traceback" not in err
