"""Whole-machine cutting (sections 8.3-8.4) and the secondary quality loop (section 7.6).

Measured from the ground-truth surface (ECAT over the simulated machine) and from the camera's
measurement of it (DPS).  ``compensated`` = with the dial gauge's static run-outs (what a user gets
before the secondary loop); ``compensated_exact_runouts_oracle`` = with the plant's exact run-outs.
Bars: the thesis' Table 8.8 and section 8.4 SDs and a quarter of the uncompensated SD for the
dial-gauge cut, the goals of the brief for the oracle.  Where the thesis' figures do not follow
from its own parameters the test asserts what the kinematics give (docstrings say so).
"""
import json

import pytest

from planer_tools import thesis_reference
from planer_bringup import cutting, machine_cli, scenarios
from planer_bringup.cutting import ORACLE
from planer_bringup.dial_gauge import DialGauge

pytestmark = pytest.mark.scenario


@pytest.fixture(scope="module")
def cut_1000(rig_identification):
    return cutting.run_cutting(1000.0, "rig", 0, rig_identification)


@pytest.fixture(scope="module")
def cut_4000(rig_identification):
    return cutting.run_cutting(4000.0, "rig", 0, rig_identification)


@pytest.fixture(scope="module")
def cut_imbalance(rig_identification):
    return cutting.run_cutting_imbalance(1500.0, "rig", 0, rig_identification)


@pytest.fixture(scope="module")
def two_knife_2400(rig_identification):
    return cutting.run_two_knife(2400.0, "rig", 0, rig_identification)


@pytest.fixture(scope="module")
def two_knife_1200(rig_identification):
    return cutting.run_two_knife(1200.0, "rig", 0, rig_identification)


@pytest.fixture(scope="module")
def loop(rig_identification):
    return cutting.run_secondary_loop(1000.0, "rig", 0, rig_identification)


def _agree(o, sd_mm=0.01, rmax_um=1.0):
    """Camera vs ground truth: same knives, SD within 0.01 mm, R_max within 1 um."""
    m = o["measured"]
    assert m["visible_knives"] == o["visible_knives"]
    assert m["width_sd_mm"] == pytest.approx(o["width_sd_mm"], abs=sd_mm)
    assert m["rmax_um"] == pytest.approx(o["rmax_um"], abs=rmax_um)
    assert m["marks"] == o["marks"] == o["expected_marks"]


def _dial_gauge_input(out, head, gauge=DialGauge()):
    """The compensated cut tracked the gauge's readings, the oracle the exact run-outs; the compensated cut's
    dynamic run-out is the gauge's error (true - measured) within 0.3 um, the oracle's 0 within 0.3 um."""
    static = out["static_measurement"]
    measured = list(gauge.measure(head, out["seed"]))
    assert static["instrument"] == "dial gauge"
    assert (static["resolution_um"], static["error_um"]) == (gauge.resolution_um, gauge.error_um)
    assert static["measured_runout_um"] == measured and static["true_runout_um"] == list(head.runout_um)
    assert measured != list(head.runout_um)                        # seed 0: the gauge is off somewhere
    assert out["reference_um"] == out["compensated"]["reference_um"] == measured
    assert out[ORACLE]["reference_um"] == list(head.runout_um) and "oracle" in out[ORACLE]["note"]
    return [t - m for t, m in zip(head.runout_um, measured)]


@pytest.mark.parametrize("rpm, bar", [(1000, 0.13), (4000, 0.25)])
def test_cutting_table_8_8(request, rpm, bar):
    """Compensated with the dial gauge's run-outs (seed 0: 1-2 um off on three knives): at most Table 8.8
    (0.13 / 0.25 mm) and a quarter of the uncompensated SD, four-knife finish.  The oracle (exact run-outs):
    the 0.03 mm goal.  Uncompensated: the kinematics of the Table 8.7 run-outs give 0.40 mm with all four
    knives visible (the thesis' 1.26 mm on beech, with knife 2 vanished, does not follow from them)."""
    out = request.getfixturevalue(f"cut_{rpm}")
    unc, comp, oracle = out["uncompensated"], out["compensated"], out[ORACLE]
    assert out["pitch_mm"] == pytest.approx(2.0)
    assert unc["width_sd_mm"] == pytest.approx(0.40, abs=0.02)
    assert unc["visible_knives"] == [1, 2, 3, 4]
    gauge_error = _dial_gauge_input(out, cutting.TABLE_8_7_CUTTERHEAD)
    assert comp["true_dynamic_runout_um"] == pytest.approx(gauge_error, abs=0.3)
    assert oracle["true_dynamic_runout_um"] == pytest.approx([0.0] * 4, abs=0.3)
    assert comp["width_sd_mm"] <= bar
    assert comp["width_sd_mm"] <= unc["width_sd_mm"] / 4
    assert oracle["width_sd_mm"] <= 0.03                       # goal, with the exact run-outs
    assert oracle["width_sd_mm"] < comp["width_sd_mm"] / 4     # what the secondary loop can still gain
    for o in (comp, oracle):
        assert o["visible_knives"] == [1, 2, 3, 4]
        assert o["rmax_um"] < unc["rmax_um"]
        assert o["controller"]["saturation_count"] == 0
        # the Table 8.7 run-outs fit the reach: placed as received (no offset, nothing clipped)
        assert o["controller"]["reference_offset_um"] == 0.0
        assert o["controller"]["reference_clipped_um"] == [0.0] * 4
        assert o["controller"]["reference_residual_tir_um"] == pytest.approx(0.0, abs=1e-12)
    # the measurement agrees with the ground truth
    for o in (unc, comp, oracle):
        _agree(o)
    assert oracle["measured"]["width_sd_mm"] <= 0.03


def test_cutting_imbalance_section_8_4(cut_imbalance):
    """4060 g mm at knife 4: about 7 um at the cutterhead (section 8.4); kinematics give about 0.66 mm
    uncompensated with all knives visible (the thesis' 3.46 mm single-knife finish does not follow).
    Compensated (dial-gauge run-out reference + the controller's imbalance cancellation): at most 0.64 mm
    and a quarter of the uncompensated SD; the oracle (exact run-outs): goal 0.05 mm."""
    unc, comp, oracle = cut_imbalance["uncompensated"], cut_imbalance["compensated"], cut_imbalance[ORACLE]
    thesis = thesis_reference.table("section_8_4_imbalance_cut")
    assert unc["vibration_um"] == pytest.approx(thesis["vibration_um_at_cutterhead"], rel=0.2)
    assert unc["width_sd_mm"] == pytest.approx(0.66, abs=0.06)
    gauge_error = _dial_gauge_input(cut_imbalance, cutting.TABLE_8_7_CUTTERHEAD)
    assert comp["true_dynamic_runout_um"] == pytest.approx(gauge_error, abs=0.3)   # the vibration is cancelled
    assert comp["width_sd_mm"] <= thesis["sd_compensated_mm"]
    assert comp["width_sd_mm"] <= unc["width_sd_mm"] / 4
    assert oracle["width_sd_mm"] <= 0.05                       # goal, with the exact run-outs
    for o in (comp, oracle):
        assert o["vibration_um"] < 1.0 and o["visible_knives"] == [1, 2, 3, 4]
    # knife 4 proud by 1 um + 7 um vibration, knife 2 opposite: dynamic TIR about 27 um (section 8.4)
    tdr = unc["true_dynamic_runout_um"]
    assert max(tdr) - min(tdr) == pytest.approx(27.0, abs=3.0)
    for o in (unc, comp, oracle):
        _agree(o)


def _placed_like_section_8_3(out):
    """Table 8.6's 70 um (as the dial gauge reads them; the oracle: exact) through the controller's placement:
    short knife down, proud knife up by the whole reach (a common offset of about -35 um), what the reach
    cannot take clipped equally at both ends.  The gauge's error moves the offset and the clip, not the
    motion: either way the knives' heights leave 70 um less twice the reach."""
    reach = out["reach_at_cutterhead_um"]
    assert 15.0 < reach < 25.0                                   # identified gain x 0.9 x 150 V x 1.26
    _dial_gauge_input(out, cutting.TABLE_8_6_CUTTERHEAD)
    measured_tir = out["reference_um"][1]
    assert out["reference_offset_um"] == out["compensated"]["controller"]["reference_offset_um"]
    assert out["residual_tir_um"] == pytest.approx(measured_tir - 2 * reach)     # what the placed reference leaves
    for key, tir in (("compensated", measured_tir), (ORACLE, 70.0)):
        ctl = out[key]["controller"]
        assert ctl["reference_offset_um"] == pytest.approx(-tir / 2)
        assert ctl["reference_clipped_um"] == pytest.approx([tir / 2 - reach, -(tir / 2 - reach)])
        # ground truth: the knives' heights at their lowest points leave the true residual (probe drift,
        # imbalance and tracking error within 1.5 um)
        assert out[key]["true_residual_tir_um"] == pytest.approx(70.0 - 2 * reach, abs=1.5)
        # the offset and the pulses are tracked without saturating: no clamp or slew event during the cut
        # (the reference switch-in may be slew-limited for a sample or two)
        assert ctl["saturation_count_cut"] == 0
        assert ctl["saturation_count"] <= 2
    assert out["uncompensated"]["true_residual_tir_um"] == pytest.approx(70.0, abs=2.0)
    # the marks follow from the residual run-out (circular-arc kinematics) within 0.05 mm
    for key in cutting.CUT_KEYS:
        short, proud = out["expected_widths_mm"][key]
        w = out[key]["mean_width_mm_per_knife"]
        assert w["2"] == pytest.approx(proud, abs=0.05)
        assert w.get("1", 0.0) == pytest.approx(short, abs=0.05)
    # beyond the reach the gauge's error does not show in the finish: the oracle cuts the same
    assert out["compensated"]["width_sd_mm"] == pytest.approx(out[ORACLE]["width_sd_mm"], abs=0.01)


def test_two_knife_2400_rpm(two_knife_2400):
    """Table 8.6, 70 um TIR, 3 mm pitch.  Compensated: the controller places the 70 um about a common offset
    within its two-sided reach (+-16.4 um at the front bearing, 41 um of the 70 at the cutterhead; the
    thesis' +-18 um fixed 46 um): both knives cut in every revolution with marks of about 1.8 / 4.2 mm
    (mean 3 mm), seen by the camera - a true two-knife finish.  Uniform 3 mm marks would need +-27.8 um,
    ~230 V, beyond the actuators.  Uncompensated the camera sees a single-knife finish (6 mm marks); the
    kinematics leave a 0.07 mm sliver of knife 1 on the cusps (vanishing needs 73 um at this pitch)."""
    out = two_knife_2400
    comp, unc = out["compensated"], out["uncompensated"]
    assert out["pitch_mm"] == pytest.approx(3.0)
    _placed_like_section_8_3(out)
    for src in (comp, comp["measured"], out[ORACLE], out[ORACLE]["measured"]):
        assert src["two_knife_finish"] and src["visible_knives"] == [1, 2]
        assert src["marks"] == src["expected_marks"] == 6
        assert src["mean_width_mm"] == pytest.approx(3.0, abs=0.02)
        assert src["min_width_mm"] > 1.5                         # the one-sided (clipped) reference gave ~1 mm
    for src in (unc, unc["measured"]):
        assert not src["two_knife_finish"]
    assert unc["measured"]["visible_knives"] == [2]
    assert unc["measured"]["mean_width_mm"] == pytest.approx(6.0, abs=0.05)
    assert unc["min_width_mm"] < 0.1
    assert comp["width_sd_mm"] < unc["width_sd_mm"] / 2
    assert comp["measured"]["width_sd_mm"] < unc["measured"]["width_sd_mm"] / 2
    _agree(comp)


def test_two_knife_1200_rpm(two_knife_1200):
    """Table 8.6 at 1200 rpm / 200 mm/s, 5 mm pitch: a two-knife finish either way (the thesis chose the
    pitch so); the compensation makes the marks more uniform (section 8.3, Figures 8.14-8.15)."""
    out = two_knife_1200
    comp, unc = out["compensated"], out["uncompensated"]
    assert out["pitch_mm"] == pytest.approx(5.0)
    _placed_like_section_8_3(out)
    for src in (unc, unc["measured"], comp, comp["measured"]):
        assert src["two_knife_finish"] and src["visible_knives"] == [1, 2]
    assert comp["min_width_mm"] > unc["min_width_mm"] + 0.8
    assert comp["width_sd_mm"] < 0.5 * unc["width_sd_mm"]
    _agree(unc)
    _agree(comp)


def test_secondary_loop_converges(loop, cut_1000):
    """Static run-outs from the dial gauge with a +-3 um setting error: within 5 passes the residual is at most
    1 um (goal 0.5 um), and the width SD is within 0.003 mm (10 % of the 0.03 mm goal) of the exact run-outs'
    SD (the oracle).  A literal 10 % of that SD (0.001-0.003 mm, i.e. 0.03-0.1 um of dynamic run-out) is below
    its own run-to-run scatter."""
    passes = loop["passes"]
    head = cutting.TABLE_8_7_CUTTERHEAD
    measured = list(cutting.SECONDARY_LOOP_GAUGE.measure(head, 0))
    assert loop["static_measurement"]["error_um"] == loop["static_error_um"] == 3.0
    assert loop["measured_static_runout_um"] == loop["static_measurement"]["measured_runout_um"] == measured
    assert passes[0]["reference_um"] == measured
    assert loop["converged"] and len(passes) <= 5
    assert passes[0]["residual_runout_um"] > 1.0
    final = passes[-1]
    assert final["residual_runout_um"] <= 1.0
    assert final["residual_runout_um"] <= 0.5                     # goal
    exact = loop["exact_reference"]["width_sd_mm"]
    assert "oracle" in loop["exact_reference"]["note"]
    assert final["width_sd_mm"] <= exact + 0.003
    assert final["width_sd_mm"] <= cut_1000[ORACLE]["width_sd_mm"] + 0.003
    # the loop gains what the dial gauge left: better than the cut compensated with the gauge's run-outs
    assert final["width_sd_mm"] < cut_1000["compensated"]["width_sd_mm"] / 4
    assert final["measured_width_sd_mm"] <= 0.03
    # each pass's reference keeps the reference knife at 0 and gets a new revision
    assert all(p["reference_um"][0] == 0.0 for p in passes)
    assert [p["revision"] for p in passes] == list(range(1, len(passes) + 1))
    # the camera's estimate follows the true dynamic run-out
    for p in passes:
        for est, true in zip(p["estimate"]["runout_um"], p["true_dynamic_runout_um"]):
            assert est == pytest.approx(true, abs=0.15)


def test_deterministic_for_a_seed(rig_identification, cut_1000):
    again = cutting.run_cutting(1000.0, "rig", 0, rig_identification)
    assert again["static_measurement"] == cut_1000["static_measurement"]
    for key in ("compensated", ORACLE):
        assert again[key]["width_sd_mm"] == cut_1000[key]["width_sd_mm"]
        assert again[key]["measured"]["width_sd_mm"] == cut_1000[key]["measured"]["width_sd_mm"]


@pytest.fixture
def fast_identification(monkeypatch, rig_identification):
    """The CLI identifies first; reuse the session's identification."""
    monkeypatch.setattr(scenarios, "identify_on_machine", lambda *a, **k: rig_identification)


def test_cli_cutting_json(fast_identification, capsys):
    assert machine_cli.main(["cutting", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "cutting" and doc["rpm"] == 1000
    assert doc["static_measurement"]["instrument"] == "dial gauge"
    assert {"resolution_um", "error_um", "measured_runout_um", "true_runout_um"} <= set(doc["static_measurement"])
    for key in ("uncompensated", "compensated", ORACLE):
        assert {"width_sd_mm", "rmax_um", "visible_knives", "measured"} <= set(doc[key])
        assert {"width_sd_mm", "rmax_um", "visible_knives"} <= set(doc[key]["measured"])
    assert doc["thesis"]["compensated_sd_mm"] == 0.13


def test_cli_secondary_loop_png_and_json(fast_identification, tmp_path, capsys):
    png = tmp_path / "loop.png"
    assert machine_cli.main(["secondary-loop", "--json", "--quiet", "--png", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["converged"] and all({"residual_runout_um", "width_sd_mm"} <= set(p) for p in doc["passes"])
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_cli_two_knife_png(fast_identification, tmp_path, capsys):
    png = tmp_path / "two.png"
    assert machine_cli.main(["two-knife", "--rpm", "1200", "--quiet", "--png", str(png)]) == 0
    assert "two-knife 1200 rpm" in capsys.readouterr().out
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("argv", [["two-knife", "--rpm", "1500"], ["cutting", "--rpm", "7000"],
                                  ["secondary-loop", "--all-speeds", "--rpm", "1000"],
                                  ["cutting", "--all-speeds", "--png", "x.png"],
                                  ["secondary-loop", "--feed-mm-s", "1000"],            # in-process: no feed flag
                                  ["secondary-loop", "--graph", "--feed-mm-s", "5000"],
                                  ["secondary-loop", "--graph", "--feed-mm-s", "nan"],
                                  ["cutting", "--hold", "linear"], ["tracking", "--hold", "cubic"],
                                  ["tracking", "--hold", "linear", "--realtime", "--processes"]])
def test_cli_bad_flags_one_line_exit_2(argv, capsys):
    assert machine_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("planer-machine: ")
