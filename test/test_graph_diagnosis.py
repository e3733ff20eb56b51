"""The classifier's diagnosis in the running machine: ``planer-machine cutting-imbalance --graph``.

Section 8.4's imbalance (4060 g mm at knife 4, 1500 rpm, 200 mm/s) on the Table 8.7 cutterhead, through the whole
graph: each cut gives defect_classifier's diagnosis of the camera's profile of its stretch beside the cutterhead's
true vibration over that stretch (the plant's ground truth).  Whether the class is right is the classifier's
business (its own tests); here: every field is there and the true vibration is the physical one.
Slow system test (about 20 s for the graph, 15 s for the in-process scenario it is compared with).
"""
import json
import math
import os
import subprocess

import pytest

pytestmark = pytest.mark.graph

DIAGNOSIS_FIELDS = {"class", "oscillations_per_rev", "amplitude_um", "confidence", "notes", "runout_um",
                    "profile_window_mm", "stretch_covered"}


@pytest.fixture(scope="module")
def graph_run():
    proc = subprocess.run(["planer-machine", "cutting-imbalance", "--graph", "--json", "--quiet", "--seed", "0"],
                          env=dict(os.environ), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_each_cut_has_the_diagnosis_of_its_stretch_and_the_true_vibration(graph_run):
    """Slow (the module's ``graph_run``: cutting-imbalance through the graph, two cuts with the camera and
    the classifier, about a minute)."""
    from planer_bringup.cutting import SECTION_8_4
    out = graph_run
    assert out["scenario"] == "cutting-imbalance" and out["graph"] == "in-process"
    assert {"spindle_plant", "lqg_controller", "dps_camera", "dps_pipeline", "defect_classifier"} <= set(out["nodes"])
    assert out["imbalance_g_mm"] == SECTION_8_4["imbalance_g_mm"] and out["rpm"] == SECTION_8_4["rpm"]
    for key in ("uncompensated", "compensated"):
        cut = out[key]
        d = cut["diagnosis"]
        assert isinstance(d, dict) and DIAGNOSIS_FIELDS <= set(d), (key, d)
        assert isinstance(d["class"], str) and d["class"]
        # "none" has no rate (NaN, null in the JSON) and amplitude 0
        assert (d["oscillations_per_rev"] is None) == (d["class"] == "none"), d
        assert math.isfinite(d["amplitude_um"]) and d["amplitude_um"] >= 0
        assert 0.0 <= d["confidence"] <= 1.0 and isinstance(d["notes"], list)
        lo, hi = cut["window_mm"]
        p0, p1 = d["profile_window_mm"]
        assert p0 < hi and p1 > lo and 0.0 < d["stretch_covered"] <= 1.0   # the camera's profile of this stretch
        assert cut["true_vibration_revolutions"] >= 1 and math.isfinite(cut["true_vibration_um"])
        first, last = cut["true_vibration_samples"]
        assert 0 <= first < last
    assert out["uncompensated"]["true_vibration_samples"][1] < out["compensated"]["true_vibration_samples"][0]


def test_the_true_vibration_is_the_plants(graph_run):
    """Uncompensated: the passive spindle's once-per-revolution vibration, as the in-process scenario's ground
    truth gives it (the same plant and seed); compensated: the controller cancels it."""
    from planer_bringup.cutting import run_cutting_imbalance
    unc, comp = graph_run["uncompensated"]["true_vibration_um"], graph_run["compensated"]["true_vibration_um"]
    inproc = run_cutting_imbalance(seed=0)
    assert unc == pytest.approx(inproc["uncompensated"]["vibration_um"], rel=0.05)
    assert unc > 2.0
    assert comp < unc / 10.0


def test_the_classifier_removes_the_gauge_readings_and_diagnoses_within_its_detection_limit(graph_run):
    """The dial gauge's readings reach defect_classifier with their +-2.5 um bound (setting error + half a
    graduation): uncompensated, the once-per-revolution imbalance within 25 % of the true vibration;
    compensated, what the gauge's errors leave on the surface is below the detection limit they set."""
    unc, comp = graph_run["uncompensated"], graph_run["compensated"]
    for cut in (unc, comp):
        d = cut["diagnosis"]
        assert d["runout_error_um"] == 2.5 and "dial gauge" in d["runout_source"], d["runout_source"]
        assert 2.0 < d["detection_limit_um"] < 6.0
    assert unc["diagnosis"]["class"] == "once_per_rev", unc["diagnosis"]["notes"]
    assert unc["diagnosis"]["amplitude_um"] == pytest.approx(unc["true_vibration_um"], rel=0.25)
    assert comp["diagnosis"]["compensation_active"]
    assert comp["diagnosis"]["class"] == "none", comp["diagnosis"]["notes"]
    assert comp["diagnosis"]["surface_amplitude_um"] < comp["diagnosis"]["detection_limit_um"]
