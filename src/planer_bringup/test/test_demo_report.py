"""out/report.md names the cutting figures honestly: compensated with the dial gauge's run-outs, the exact-run-out
oracle beside it, and the vibration's zero run-out reference; every number it writes is one of out/demo.json's."""
import json
import re

from planer_bringup import demo, demo_report
import pytest

pytestmark = pytest.mark.unit

ORACLE = demo_report.ORACLE


def _cut(sd, cam_sd, rmax, knives):
    return {"width_sd_mm": sd, "rmax_um": rmax, "visible_knives": knives, "marks": 12, "expected_marks": 12,
            "measured": {"width_sd_mm": cam_sd, "visible_knives": knives}, "_profile": ([], [])}


def _summary():
    cut = {"rpm": 1000.0, "feed_mm_s": 133.3333, "pitch_mm": 2.0, "nodes": ["spindle_plant", "lqg_controller"],
           "identification": "order 2, fit 98.1 % (half-split validation)",
           "static_measurement": {"instrument": "dial gauge", "resolution_um": 1.0, "error_um": 2.0,
                                  "max_error_um": 2.5, "seed": 0, "measured_runout_um": [0.0, -11.0, 0.0, 0.0],
                                  "true_runout_um": [0.0, -12.0, -2.0, 1.0]},
           "uncompensated": _cut(0.4008, 0.4013, 16.4488, [1, 2, 3, 4]),
           "compensated": _cut(0.0913, 0.0946, 10.4607, [1, 2, 3, 4]),
           ORACLE: dict(_cut(0.0021, 0.0052, 8.1135, [1, 2, 3, 4]), note="oracle"),
           "thesis": {"table": "8.8", "uncompensated_sd_mm": 1.26, "compensated_sd_mm": 0.13,
                      "uncompensated_rmax_um": 21.55, "compensated_rmax_um": 7.9}}
    loop = {"rpm": 1000.0, "static_error_um": 3.0, "converged": True, "passes_run": 1, "final_width_sd_mm": 0.0123,
            "exact_reference": {"width_sd_mm": 0.0031},
            "passes": [{"pass": 1, "revision": 1, "reference_um": [0.0, -11.0, 0.0, 0.0],
                        "estimate_um": [0.0, -11.9, -1.8, 0.9], "residual_runout_um": 0.4321,
                        "width_sd_mm": 0.0123, "update": "converged"}]}

    def vib(amp, sd, knives, ref, true_um, diagnosed_um):
        return {"front_bearing_amplitude_um": amp, "width_sd_mm": sd, "visible_knives": knives, "rmax_um": 14.0321,
                "runout_reference_um": ref, "true_runout_um": [0.0, -12.0, -2.0, 1.0], "true_vibration_um": true_um,
                "diagnosis": {"class": "once_per_rev", "oscillations_per_rev": 1.0123, "amplitude_um": diagnosed_um,
                              "confidence": 0.8765, "notes": ["it cannot be told from knife run-out"]}}
    vibration = {"rpm": 3000.0, "imbalance_g_mm": 735.0,
                 "uncontrolled": vib(4.9655, 0.7388, [3, 4], None, 6.2571, 3.0762),
                 "controlled": vib(0.041, 0.5873, [1, 3, 4], [0.0, 0.0, 0.0, 0.0], 0.0523, 2.9)}
    diag = {"defect": "13 um once per revolution", "class": "once_per_rev", "per_rev": 1.0, "amplitude_um": 12.87,
            "confidence": 0.93, "visible_knives": [1, 2, 4], "knives_leaving_marks": 3,
            "heldout": {"scored": 210, "borderline_not_scored": 14, "accuracy": 0.9476, "per_rev_correct": 0.9619,
                        "amplitude_within_20_pct": 0.8571, "vibration_records": 147, "classes": ["none", "once"],
                        "per_knife": {"4": {"accuracy": 0.9667, "confusion_truth_by_diagnosed": [[9, 1], [0, 20]]}}}}
    return demo._rounded({"cutting": cut, "secondary_loop": loop, "vibration": vibration, "diagnosis": diag})


def _report(tmp_path):
    return demo_report.write_report(_summary(), tmp_path).read_text()


def test_cutting_table_names_the_dial_gauge_figure_and_the_oracle_beside_it(tmp_path):
    text = _report(tmp_path)
    head = next(line for line in text.splitlines() if "uncompensated" in line and line.startswith("|"))
    cells = [c.strip() for c in head.strip("|").split("|")]
    assert cells == ["", "uncompensated", "compensated (dial-gauge run-outs)", "exact run-outs (oracle)",
                     "thesis (Table 8.8)"]
    sd = next(line for line in text.splitlines() if line.startswith("| width SD, eq. 8.2, ground truth"))
    assert [c.strip() for c in sd.strip("|").split("|")][1:4] == ["0.4008", "0.0913", "0.0021"]
    assert f"`{ORACLE}` in `out/demo.json`" in text and "no measurement gives them" in text
    assert "reads [0.0, -11.0, 0.0, 0.0] um for the true [0.0, -12.0, -2.0, 1.0] um" in text
    assert "+-2.0 um setting error" in text


def test_vibration_says_it_is_imbalance_only_with_a_zero_reference(tmp_path):
    text = _report(tmp_path)
    assert "zero run-out reference ([0.0, 0.0, 0.0, 0.0] um)" in text
    assert "(probes minus reference)" not in text
    amp = next(line for line in text.splitlines() if line.startswith("| once-per-revolution amplitude"))
    assert [c.strip() for c in amp.strip("|").split("|")][1:] == ["4.9655", "0.041"]


def test_vibration_gives_the_diagnosis_beside_the_true_vibration(tmp_path):
    lines = _report(tmp_path).splitlines()

    def cells(prefix):
        return [c.strip() for c in next(x for x in lines if x.startswith(prefix)).strip("|").split("|")][1:]
    assert cells("| defect_classifier on the camera's profile") == [
        "once_per_rev, 1.0123 per rev, 3.0762 um, confidence 0.8765", "once_per_rev, 1.0123 per rev, 2.9 um, "
        "confidence 0.8765"]
    assert cells("| true vibration at the cutterhead") == ["6.2571", "0.0523"]


def test_a_diagnosis_without_the_newer_fields_still_reads():
    assert demo_report.diagnosis_text({"class": "none", "amplitude_um": 0.1}) == "none, 0.1 um"
    assert demo_report.diagnosis_text(None) == "no diagnosis"


# numbers the report's own text carries (equation, table and section numbers, the thesis' beech figure)
TEXT_CONSTANTS = {"8.2", "8.7", "8.8", "1.26", "5.3", "20"}


def _numbers(obj) -> set:
    if isinstance(obj, dict):
        return set().union(*(_numbers(v) for v in obj.values())) if obj else set()
    if isinstance(obj, list):
        return set().union(*(_numbers(v) for v in obj)) if obj else set()
    if isinstance(obj, str):
        return set(re.findall(r"-?\d+(?:\.\d+)?", obj))
    if isinstance(obj, bool) or obj is None:
        return set()
    return {str(obj), str(abs(obj))}


def test_every_number_in_the_report_is_in_the_json(tmp_path):
    summary = _summary()
    text = _report(tmp_path)
    in_json = _numbers(json.loads(json.dumps(demo._public(summary)))) | TEXT_CONSTANTS
    for line in text.splitlines():
        if line.startswith("!["):
            continue
        for n in re.findall(r"(?<![\w.])-?\d+(?:\.\d+)?", line):
            assert n.lstrip("-") in in_json or n in in_json, (n, line)
