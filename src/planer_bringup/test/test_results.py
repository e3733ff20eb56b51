"""docs/results.md is rendered from the demo/bench/soak JSON: the numbers it was given, or a one-line refusal."""
import datetime as dt
import json

import pytest

from planer_bringup import results

# These tests are about rendering: every JSON counts as current (test_results_provenance.py tests staleness).
pytestmark = [pytest.mark.unit, pytest.mark.usefixtures("current_figures")]


@pytest.fixture
def current_figures(monkeypatch):
    monkeypatch.setattr(results, "staleness", lambda commit, repo: None)

ORACLE = "compensated_exact_runouts_oracle"

DEMO = {
    "surface_defect": {"visible_knives": [3], "pitch_mm": 1.25, "marks": 7},
    "diagnosis": {"defect": "13 um once per revolution", "class": "once_per_rev", "per_rev": 0.9876,
                  "amplitude_um": 9.1234, "confidence": 0.45,
                  "heldout": {"records": 111, "scored": 110, "accuracy": 0.9321, "per_rev_correct": 0.8765,
                              "amplitude_within_20_pct": 0.7654, "per_knife": {"2": {"accuracy": 0.5432}}}},
    "cutting": {"rpm": 1000.0, "feed_mm_s": 133.3333, "graph": "in-process", "identification": "order 2",
                "uncompensated": {"width_sd_mm": 0.4321, "rmax_um": 16.1111, "marks": 12, "expected_marks": 12,
                                  "measured": {"width_sd_mm": 0.4322, "rmax_um": 16.2222}},
                "compensated": {"width_sd_mm": 0.0017, "rmax_um": 8.3333, "marks": 11, "expected_marks": 12,
                                "measured": {"width_sd_mm": 0.0041, "rmax_um": 7.4444}},
                "thesis": {"table": "8.8", "uncompensated_sd_mm": 1.26, "compensated_sd_mm": 0.13},
                "simulated_s": 12.7, "wall_s": 14.5678},
    "secondary_loop": {"static_error_um": 3.0, "converged": True, "passes_run": 1,
                       "passes": [{"pass": 1, "revision": 1, "residual_runout_um": 2.7777, "width_sd_mm": 0.1234,
                                   "measured_width_sd_mm": 0.1299, "update": "updated"}],
                       "exact_reference": {"width_sd_mm": 0.0023}, "wall_s": 39.1},
    "vibration": {"rpm": 3000.0, "imbalance_g_mm": 735.0,
                  "uncontrolled": {"front_bearing_amplitude_um": 4.9999, "width_sd_mm": 0.7777, "rmax_um": 14.5,
                                   "visible_knives": [3, 4], "diagnosis": {"class": "twice_per_rev"}},
                  "controlled": {"front_bearing_amplitude_um": 0.7111, "width_sd_mm": 0.0155, "rmax_um": 2.25,
                                 "visible_knives": [1, 2, 3, 4], "diagnosis": {"class": "none"}}},
    "demo_wall_s": 98.5,
}
BENCH = {
    "surface": {"surface": {"profiles_per_s": 1234.5678, "points_per_path": 49, "height_error_um": 0.007123,
                            "target_height_error_um": 0.01, "speedup_vs_baseline_at_target": 11.81,
                            "baseline": {"points_per_path": 4001, "height_error_um": 0.00765,
                                         "profiles_per_s": 115.9}}},
    "controller_node": {"node_latency": [{"processes": 2, "p50_us": 344.4, "p99_us": 4175.5, "max_us": 10862.7,
                                          "missed_deadlines": 4472, "samples": 10500}]},
    "vision": {"error": "exit 1"},
}
NOW = dt.datetime(2026, 1, 2, 3, 4, tzinfo=dt.timezone.utc)


@pytest.fixture
def inputs(tmp_path):
    (tmp_path / "demo.json").write_text(json.dumps(DEMO))
    (tmp_path / "bench.json").write_text(json.dumps(BENCH))
    return {"demo": tmp_path / "demo.json", "bench": tmp_path / "bench.json", "soak": tmp_path / "soak.json"}


def test_the_document_carries_the_numbers_it_was_given_and_says_from_where(inputs):
    text, notes = results.render(inputs, now=NOW)
    for number in ("0.4321", "0.4322", "0.0017", "0.0041", "16.1111", "11 / 12", "2.7777", "0.0023", "4.9999",
                   "0.7111", "9.1234", "0.9321", "0.5432", "1.25 mm", "98.5 s", "twice_per_rev"):
        assert number in text, number
    # bench timings to four significant digits, integers as they are
    for number in ("1235 profiles/s", "0.007123 um", "4001 points", "11.81x", "| 2 | 344.4 | 4176 | 10863 |",
                   "4472 of 10500"):
        assert number in text, number
    assert "### vision" in text and "Failed: exit 1." in text
    assert "Generated 2026-01-02 03:04 UTC" in text
    assert f"from `{inputs['demo']}`, `{inputs['bench']}`." in text
    assert text.count("## Demo") == 1 and text.count("## Benchmarks") == 1 and "## Soak" not in text
    assert notes == [f"results: {inputs['soak']} is missing (`make soak` writes it); no Soak section"]


def test_a_missing_input_keeps_its_previous_section_and_the_hand_section_survives(inputs, tmp_path):
    previous, _ = results.render(inputs, now=NOW)
    previous += "## Measured by hand\n\nTwo knives: 1.18 mm (`planer-machine two-knife --json`).\n"
    inputs["bench"].unlink()
    text, notes = results.render(inputs, previous=previous, now=NOW)
    assert "1235 profiles/s" in text and "kept from the previous version: Benchmarks." in text
    assert "Two knives: 1.18 mm (`planer-machine two-knife --json`)." in text
    assert any("bench.json is missing" in n and "kept the previous Benchmarks section" in n for n in notes)


@pytest.mark.parametrize("content, message", [
    ("{not json", "demo.json: not JSON (Expecting property name enclosed in double quotes at line 1 column 2)"),
    ("[1, 2]", "demo.json: expected a JSON object at the top, got list"),
    (json.dumps({"cutting": {**DEMO["cutting"], "compensated": {"width_sd_mm": 0.1}}}),
     "demo.json: missing cutting.compensated.measured"),
    (json.dumps({"cutting": {**DEMO["cutting"], ORACLE: {"width_sd_mm": 0.1}}}),
     "demo.json: missing cutting.compensated_exact_runouts_oracle.measured"),
    (json.dumps({**DEMO, "secondary_loop": {**DEMO["secondary_loop"], "passes": [{"pass": 1}]}}),
     "demo.json: missing secondary_loop.passes.0.revision"),
    (json.dumps({**DEMO, "demo_wall_s": "fast"}), "demo.json: demo_wall_s should be a number, got 'fast'"),
    (json.dumps({"other": 1}), "demo.json: none of surface_defect, diagnosis, cutting, secondary_loop, vibration"),
])
def test_a_malformed_file_is_refused_with_one_line_and_nothing_is_written(inputs, tmp_path, capsys, content,
                                                                           message):
    inputs["demo"].write_text(content)
    out = tmp_path / "docs" / "results.md"
    code = results.main(["--demo", str(inputs["demo"]), "--bench", str(inputs["bench"]), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith("results: ") and message in err, err
    assert not out.exists()


def test_main_writes_the_document_and_names_each_missing_file(inputs, tmp_path, capsys):
    out = tmp_path / "docs" / "results.md"
    code = results.main(["--demo", str(inputs["demo"]), "--bench", str(tmp_path / "nothing.json"),
                         "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0 and "0.4321" in out.read_text()
    assert "nothing.json is missing (`make bench` writes it)" in err and f"wrote {out}" in err


DIAL_GAUGE_CUTTING = {
    **DEMO["cutting"],
    "static_measurement": {"instrument": "dial gauge", "resolution_um": 1.0, "error_um": 2.0, "seed": 0,
                           "measured_runout_um": [0.0, -11.0, 0.0, 0.0], "true_runout_um": [0.0, -12.0, -2.0, 1.0]},
    "compensated": {"width_sd_mm": 0.0913, "rmax_um": 10.4607, "marks": 12, "expected_marks": 12,
                    "measured": {"width_sd_mm": 0.0946, "rmax_um": 10.1234}},
    ORACLE: {"width_sd_mm": 0.0021, "rmax_um": 8.1135, "marks": 12, "expected_marks": 12,
             "measured": {"width_sd_mm": 0.0052, "rmax_um": 7.9876}, "note": "oracle"}}


def _cutting_rows(text):
    section = text[text.index("### Cutting"):text.index("### Secondary loop")]
    return section, [[c.strip() for c in line.strip("|").split("|")] for line in section.splitlines()
                     if line.startswith("| ") and "width SD" not in line]


def test_cutting_names_the_dial_gauge_figure_and_the_oracle_beside_it(inputs):
    vibration = {**DEMO["vibration"], "controlled": {**DEMO["vibration"]["controlled"],
                                                     "runout_reference_um": [0.0, 0.0, 0.0, 0.0]}}
    inputs["demo"].write_text(json.dumps({**DEMO, "cutting": DIAL_GAUGE_CUTTING, "vibration": vibration}))
    text, _ = results.render(inputs, now=NOW)
    section, rows = _cutting_rows(text)
    assert rows == [["uncompensated", "0.4321", "0.4322", "16.1111", "16.2222", "12 / 12"],
                    ["compensated (dial-gauge run-outs)", "0.0913", "0.0946", "10.4607", "10.1234", "12 / 12"],
                    ["exact run-outs (oracle)", "0.0021", "0.0052", "8.1135", "7.9876", "12 / 12"]]
    assert ("a dial gauge (1.0 um graduation, +-2.0 um setting error, seed 0) reads [0.0, -11.0, 0.0, 0.0] um "
            "for the true [0.0, -12.0, -2.0, 1.0] um") in section
    assert f"(`{ORACLE}`): no measurement gives them" in section
    assert "the exact run-outs (oracle) give 0.0023 mm" in text
    assert "zero run-out reference ([0.0, 0.0, 0.0, 0.0] um)" in text


def test_an_older_demo_json_still_renders_and_its_exact_runout_figure_is_named_the_oracle(inputs):
    inputs["demo"].write_text(json.dumps({**DEMO, "cutting": {**DEMO["cutting"],
                                                              "static_runout_um": [0.0, -12.0, -2.0, 1.0]}}))
    text, _ = results.render(inputs, now=NOW)
    section, rows = _cutting_rows(text)
    assert [r[:2] for r in rows] == [["uncompensated", "0.4321"], ["compensated, exact run-outs (oracle)", "0.0017"]]
    assert "from before the dial gauge" in section and "there is no dial-gauge figure" in section
    assert "dial-gauge run-outs" not in section and "zero run-out reference" not in text
    # without either key (the oldest files), the row is as it always was
    inputs["demo"].write_text(json.dumps(DEMO))
    assert [r[0] for r in _cutting_rows(results.render(inputs, now=NOW)[0])[1]] == ["uncompensated", "compensated"]


def test_the_cut_keys_and_labels_are_the_demo_reports():
    from planer_bringup import cutting, demo_report, results_sections
    assert results_sections.ORACLE == cutting.ORACLE == demo_report.ORACLE
    assert results_sections.COMPENSATED_LABEL == demo_report.COMPENSATED
    assert results_sections.ORACLE_LABEL == demo_report.ORACLE_LABEL


def _window(t_end_s, **over):
    w = {"t_end_s": t_end_s, "samples": 60000, "fresh": 59000, "predicted": 990, "held": 0, "zero": 10,
         "driver_watchdog_trips": 1, "late": 3, "skipped": 0, "stale_commands": 0, "missed_deadlines": 1000,
         "predicted_fraction": 0.0165, "zero_fraction": 0.00017, "p50_us": 410.0, "p99_us": 2890.0,
         "watchdog_trips": 2, "rearms": 2, "tracking_fraction": 0.9981, "controller_mode": 2, "last_fault_reason": "",
         "load_avg_1min": 3.1, "rss_mb_plant": 101.5, "rss_mb_controller": 88.25, "rss_mb": 189.8}
    w.update(over)
    return w


SOAK = {"soak": {
    "minutes": 2.0, "horizon_samples": 50, "load_processes": 2, "rt_priority": 20,
    "windows": [_window(60.0), _window(120.0, p50_us=None, p99_us=None, predicted_fraction=None, zero=None,
                                       rss_mb_controller=88.75)],
    "missed_deadlines_total": 2000, "watchdog_trips_total": 4, "driver_watchdog_trips_total": 2, "zero_total": 10,
    "predicted_total": 1980, "rearms_total": 4, "samples_total": 120000, "predicted_fraction": 0.0165,
    "tracking_fraction_min": 0.9981, "rss_growth_mb_first_to_last_window": 0.5, "rss_growth_mb_plant": 0.0,
    "rss_growth_mb_controller": 0.5, "deadline": None,
    "baseline_horizon_0": {"minutes": 1.0, "horizon_samples": 0, "load_processes": 2,
                           "windows": [_window(60.0, predicted=0, zero=777, driver_watchdog_trips=31)],
                           "watchdog_trips_total": 12, "driver_watchdog_trips_total": 31, "zero_total": 777,
                           "rearms_total": 12, "samples_total": 60000, "predicted_fraction": 0.0,
                           "tracking_fraction_min": None, "rss_growth_mb_plant": None,
                           "rss_growth_mb_controller": None},
    "ratio_to_baseline_per_minute": {"watchdog_trips": 0.1667, "driver_watchdog_trips": 0.03226,
                                     "zero_periods": None},
    "default_policy": {"minutes": 1.0, "horizon_samples": 50, "load_processes": 2, "rt_priority": 0,
                       "windows": [_window(60.0, zero=444, driver_watchdog_trips=7)], "samples_total": 60000}}}


def _rt(figure_value, horizon, load, predicted_fraction, driver, controller):
    return {"average_error_pct": figure_value, "horizon_samples": horizon, "load_processes": load,
            "deadline": {"predicted_fraction": predicted_fraction, "driver_watchdog_trips": driver,
                         "controller_watchdog_trips": controller, "latency_p50_us": float("nan")}}


REALTIME = {"rpm": 3000.0, "preset": "rig", "seed": 0, "lockstep_identification": {"fit_pct": 97.5, "order": 4},
            "scenarios": {"tracking": {"figure": "average_error_pct", "lockstep": {"average_error_pct": 0.2468},
                                       "realtime": {"horizon_50_load_0": _rt(0.3969, 50, 0, 0.0421, 0, 0),
                                                    "horizon_0_load_2": _rt(11.25, 0, 2, 0.0, 17, 3),
                                                    "horizon_50_load_2_rr_20": dict(_rt(0.1451, 50, 2, 0.0221,
                                                                                          0, 0), rt_priority=20)}}},
            "realtime_identify_load_2": dict(_rt(0.5123, 50, 2, 0.0777, 1, 0), lockstep_fit_pct=97.5,
                                             realtime_fit_pct=96.25)}


def test_the_soak_renders_its_windows_and_the_baseline_with_missing_figures_as_dashes(inputs):
    inputs["soak"].write_text(json.dumps(SOAK))
    text, notes = results.render(inputs, now=NOW)
    soak = text[text.index("## Soak"):]
    assert notes == []
    assert ("Closed loop: 2 min at 1 kHz real time, horizon 50 samples, 2 load processes, plant and controller at "
            "SCHED_RR 20: 120000 periods") in soak
    assert "watchdog trips 2 driver + 4 controller, 4 re-arms" in soak
    assert "| 60 | 60000 | 59000 | 990 | 0 | 10 | 1 | 2 | 2 | 410 | 2890 | 101.5 | 88.25 |" in soak
    assert "| 120 | 60000 | 59000 | 990 | 0 | - | 1 | 2 | 2 | - | - | 101.5 | 88.75 |" in soak
    assert "Baseline: 1 min at 1 kHz real time, horizon 0 samples, 2 load processes, plant and controller at -" in soak
    assert ("Default policy: 1 min at 1 kHz real time, horizon 50 samples, 2 load processes, plant and controller "
            "at the default policy: 60000 periods") in soak and "| 444 | 7 |" in soak
    assert "| 777 | 31 |" in soak
    assert "tracking at least - of each window; RSS growth - MB plant" in soak
    assert "controller watchdog trips 0.1667x, driver watchdog trips 0.03226x, zero periods -." in soak


def test_a_malformed_soak_window_is_one_line(inputs, tmp_path, capsys):
    inputs["soak"].write_text(json.dumps({"soak": {"minutes": 1.0, "windows": [_window(60.0, fresh="many")]}}))
    code = results.main(["--soak", str(inputs["soak"]), "--out", str(tmp_path / "r.md")])
    err = capsys.readouterr().err
    assert code == 2 and "soak.json: soak.windows.0.fresh should be a number, got 'many'" in err, err
    inputs["soak"].write_text(json.dumps({"soak": {"minutes": 1.0, "windows": [{"samples": 5}]}}))
    assert results.main(["--soak", str(inputs["soak"]), "--out", str(tmp_path / "r.md")]) == 2
    assert "missing soak.windows.0.t_end_s" in capsys.readouterr().err


def test_the_realtime_bench_renders_a_row_per_run_beside_the_lockstep_figure(inputs):
    inputs["bench"].write_text(json.dumps({**BENCH, "realtime": REALTIME,
                                           "controller_node": {"node_latency": [
                                               {"processes": 1, "p50_us": None, "p99_us": None, "max_us": None,
                                                "missed_deadlines": 0, "samples": 10500}]}}))
    text, _ = results.render(inputs, now=NOW)
    assert "### realtime" in text and "at 3000 rpm (rig preset)" in text
    assert "| tracking | 50 | 0 | default | average_error_pct | 0.3969 | 0.2468 | 0.0421 | 0 + 0 |" in text
    assert "| tracking | 0 | 2 | default | average_error_pct | 11.25 | 0.2468 | 0 | 17 + 3 |" in text
    assert "| tracking | 50 | 2 | RR 20 | average_error_pct | 0.1451 | 0.2468 | 0.0221 | 0 + 0 |" in text
    assert ("| tracking, Identify in real time (fit 96.25 %, lock-step 97.5 %) | 50 | 2 | default | "
            "average_error_pct | 0.5123 | - | 0.0777 | 1 + 0 |") in text
    assert "| 1 | - | - | - | 0 of 10500 |" in text


def test_the_soak_renders_each_nodes_memory_in_the_launched_graph(inputs):
    memory = {"minutes": 10.0, "bars": {"max_node_rss_mb": 500.0, "max_growth_pct_after_first_minute": 5.0},
              "nodes": {"dps_camera": {"rss_mb_first_minute": 310.5, "rss_mb_peak": 333.3, "rss_mb_last": 333.3,
                                       "growth_pct_after_first_minute": 7.35, "within_bars": False},
                        "lqg_controller": {"rss_mb_first_minute": 101.0, "rss_mb_peak": 101.2, "rss_mb_last": 101.1,
                                           "growth_pct_after_first_minute": 0.1, "within_bars": True}}}
    inputs["soak"].write_text(json.dumps({"soak": {**SOAK["soak"], "graph_memory": memory}}))
    text, _ = results.render(inputs, now=NOW)
    assert "launched machine graph over 10 min" in text and "at most 500 MB" in text
    assert "| `dps_camera` | 310.5 | 333.3 | 333.3 | 7.35 | **no** |" in text
    assert "| `lqg_controller` | 101 | 101.2 | 101.1 | 0.1 | yes |" in text
