"""docs/results.md is rendered from the demo/bench/soak JSON: the numbers it was given, or a one-line refusal."""
import datetime as dt
import json

import pytest

from planer_bringup import results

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
