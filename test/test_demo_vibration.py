"""The demo's vibration step (``machine_graph.run_graph_vibration``) is imbalance vibration only: a zero run-out
reference, so no exact run-out (an oracle) reaches the controller, and nothing is subtracted from the probes.

Slow system test (~20 s): the whole graph in this process, 735 g mm at 3000 rpm, lqg_controller identified
through Identify; the diagnosis of the camera's profile is reported beside the cutterhead's true vibration over
the same stretch (the plant's ground truth).  Seen by hand (seed 0): 4.97 um without cancellation
(zero_controller), 0.041 um with it; width SD 0.74 -> 0.59 mm, knives [3, 4] -> [1, 3, 4] (the Table 8.7
run-outs stay uncompensated on both sides).  With the exact run-outs as reference (before), the controlled
figure read 0.72 um: the pulses' tracking error, not the imbalance.
"""
import pytest

from planer_bringup.cutting import TABLE_8_7_CUTTERHEAD
from planer_bringup.machine_graph import run_graph_vibration

pytestmark = pytest.mark.graph


@pytest.fixture(scope="module")
def controlled():
    out = run_graph_vibration(True, 3000.0, 200.0, 735.0)
    print({k: out[k] for k in ("front_bearing_amplitude_um", "width_sd_mm", "visible_knives")})   # pytest -s
    return out


def test_the_controller_gets_a_zero_runout_reference_and_cancels_the_imbalance(controlled):
    """Slow (the module's ``controlled`` run: the demo's vibration graph, identified and cut, about 40 s)."""
    assert controlled["runout_reference_um"] == [0.0] * TABLE_8_7_CUTTERHEAD.knives
    assert controlled["true_runout_um"] == list(TABLE_8_7_CUTTERHEAD.runout_um)
    assert "zero run-out reference" in controlled["reference"]
    assert "runout_reference" in controlled["nodes"] and "lqg_controller" in controlled["nodes"]
    # 735 g mm at 3000 rpm: about 5 um uncancelled (zero_controller); cancelled well under a tenth of it
    assert controlled["front_bearing_amplitude_um"] < 0.3
    # the run-outs are left on the surface: knife 2 (-12 um) is cut away at this 1 mm pitch
    assert 2 not in controlled["visible_knives"] and controlled["width_sd_mm"] > 0.3


def test_the_diagnosis_of_the_stretch_is_given_beside_the_cutterheads_true_vibration(controlled):
    d = controlled["diagnosis"]
    assert {"class", "oscillations_per_rev", "amplitude_um", "confidence", "notes"} <= set(d)
    assert 0.0 <= d["confidence"] <= 1.0
    # the plant's ground truth over the diagnosed stretch: the cancelled imbalance, far below the 5 um
    assert controlled["true_vibration_revolutions"] >= 1 and controlled["true_vibration_um"] < 0.3
    # the gauge's readings removed, what their errors leave is below the limit they set: no vibration
    assert d["class"] == "none" and d["surface_amplitude_um"] < d["detection_limit_um"], d["notes"]


@pytest.fixture(scope="module")
def uncontrolled():
    return run_graph_vibration(False, 3000.0, 200.0, 735.0)


def test_without_cancellation_the_gauge_readings_are_removed_and_the_imbalance_diagnosed(uncontrolled):
    """zero_controller compensates nothing, yet defect_classifier knows the dial gauge's readings (given apart
    from any reference) and removes them from the marks: the imbalance is diagnosed once per revolution, its
    amplitude beside the cutterhead's true vibration.
    Slow: the module's ``uncontrolled`` run of the whole graph with the classifier, about a minute."""
    d = uncontrolled["diagnosis"]
    gauge = uncontrolled["static_measurement"]["measured_runout_um"]
    assert "dial gauge" in d["runout_source"] and not d["compensation_active"]
    assert sorted(d["removed_offset_um"]) == pytest.approx(sorted(v - min(gauge) for v in gauge))
    assert d["class"] == "once_per_rev", d["notes"]
    assert d["probe_source"] == "spindle_sample" and d["probe_amplitude_um"] > 2.0
    assert uncontrolled["true_vibration_um"] > 4.0 and d["amplitude_um"] > 0.5 * uncontrolled["true_vibration_um"]
