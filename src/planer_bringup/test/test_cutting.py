"""Whole-machine cutting (sections 8.3-8.4) and the secondary quality loop (section 7.6).

Measured from the ground-truth surface (ECAT over the simulated machine) and from the camera's
measurement of it (DPS).  Bars: the thesis' Table 8.8 and section 8.4 SDs, a quarter of the
uncompensated SD, the goals of the brief.  Where the thesis' figures do not follow from its own
parameters the test asserts what the kinematics give (docstrings say so).
"""
import json

import pytest

from planer_tools import thesis_reference
from planer_bringup import cutting, machine_cli, scenarios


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


@pytest.mark.parametrize("rpm, bar", [(1000, 0.13), (4000, 0.25)])
def test_cutting_table_8_8(request, rpm, bar):
    """Compensated: at most Table 8.8 (0.13 / 0.25 mm), a quarter of the uncompensated SD and the 0.03 mm
    goal, four-knife finish.  Uncompensated: the kinematics of the Table 8.7 run-outs give 0.40 mm with
    all four knives visible (the thesis' 1.26 mm on beech, with knife 2 vanished, does not follow from them)."""
    out = request.getfixturevalue(f"cut_{rpm}")
    unc, comp = out["uncompensated"], out["compensated"]
    assert out["pitch_mm"] == pytest.approx(2.0)
    assert unc["width_sd_mm"] == pytest.approx(0.40, abs=0.02)
    assert unc["visible_knives"] == [1, 2, 3, 4]
    assert comp["width_sd_mm"] <= bar
    assert comp["width_sd_mm"] <= unc["width_sd_mm"] / 4
    assert comp["width_sd_mm"] <= 0.03                         # goal
    assert comp["visible_knives"] == [1, 2, 3, 4]
    assert comp["rmax_um"] < unc["rmax_um"]
    assert comp["controller"]["saturation_count"] == 0
    # the Table 8.7 run-outs fit the reach: placed as received (no offset, nothing clipped)
    assert comp["controller"]["reference_offset_um"] == 0.0
    assert comp["controller"]["reference_clipped_um"] == [0.0] * 4
    assert comp["controller"]["reference_residual_tir_um"] == pytest.approx(0.0, abs=1e-12)
    # the measurement agrees with the ground truth
    _agree(unc)
    _agree(comp)
    assert comp["measured"]["width_sd_mm"] <= 0.03


def test_cutting_imbalance_section_8_4(cut_imbalance):
    """4060 g mm at knife 4: about 7 um at the cutterhead (section 8.4); kinematics give about 0.66 mm
    uncompensated with all knives visible (the thesis' 3.46 mm single-knife finish does not follow).
    Compensated (run-out reference + the controller's imbalance cancellation): at most 0.64 mm, a quarter
    of the uncompensated SD, goal 0.05 mm."""
    unc, comp = cut_imbalance["uncompensated"], cut_imbalance["compensated"]
    thesis = thesis_reference.table("section_8_4_imbalance_cut")
    assert unc["vibration_um"] == pytest.approx(thesis["vibration_um_at_cutterhead"], rel=0.2)
    assert unc["width_sd_mm"] == pytest.approx(0.66, abs=0.06)
    assert comp["width_sd_mm"] <= thesis["sd_compensated_mm"]
    assert comp["width_sd_mm"] <= unc["width_sd_mm"] / 4
    assert comp["width_sd_mm"] <= 0.05                         # goal
    assert comp["vibration_um"] < 1.0 and comp["visible_knives"] == [1, 2, 3, 4]
    # knife 4 proud by 1 um + 7 um vibration, knife 2 opposite: dynamic TIR about 27 um (section 8.4)
    tdr = unc["true_dynamic_runout_um"]
    assert max(tdr) - min(tdr) == pytest.approx(27.0, abs=3.0)
    _agree(unc)
    _agree(comp)


def _placed_like_section_8_3(out):
    """Table 8.6's 70 um through the controller's placement: short knife down, proud knife up by the whole
    reach (about a -35 um common offset), what the reach cannot take clipped equally at both ends."""
    reach = out["reach_at_cutterhead_um"]
    assert 15.0 < reach < 25.0                                   # identified gain x 0.9 x 150 V x 1.26
    assert out["reference_um"] == [0.0, 70.0]                    # the full Table 8.6 run-outs, eq. 7.1
    assert out["reference_offset_um"] == pytest.approx(-35.0)
    assert out["reference_clipped_um"] == pytest.approx([35.0 - reach, -(35.0 - reach)])
    assert out["residual_tir_um"] == pytest.approx(70.0 - 2 * reach)
    comp, unc = out["compensated"], out["uncompensated"]
    # ground truth: the knives' heights at their lowest points leave the planned residual (probe drift,
    # imbalance and tracking error within 1.5 um); uncompensated the 70 um are all there
    assert comp["true_residual_tir_um"] == pytest.approx(out["residual_tir_um"], abs=1.5)
    assert unc["true_residual_tir_um"] == pytest.approx(70.0, abs=2.0)
    # the offset and the pulses are tracked without saturating: no clamp or slew event during the cut
    # (the reference switch-in may be slew-limited for a sample or two)
    assert comp["controller"]["saturation_count_cut"] == 0
    assert comp["controller"]["saturation_count"] <= 2
    # the marks follow from the residual run-out (circular-arc kinematics) within 0.05 mm
    for key in ("uncompensated", "compensated"):
        short, proud = out["expected_widths_mm"][key]
        w = out[key]["mean_width_mm_per_knife"]
        assert w["2"] == pytest.approx(proud, abs=0.05)
        assert w.get("1", 0.0) == pytest.approx(short, abs=0.05)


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
    for src in (comp, comp["measured"]):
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
    """Static run-outs +-3 um off: within 5 passes the residual is at most 1 um (goal 0.5 um), and the width
    SD is within 0.003 mm (10 % of the 0.03 mm goal) of the exact run-outs' SD.  A literal 10 % of that SD
    (0.001-0.003 mm, i.e. 0.03-0.1 um of dynamic run-out) is below its own run-to-run scatter."""
    passes = loop["passes"]
    assert loop["converged"] and len(passes) <= 5
    assert passes[0]["residual_runout_um"] > 1.0
    final = passes[-1]
    assert final["residual_runout_um"] <= 1.0
    assert final["residual_runout_um"] <= 0.5                     # goal
    exact = loop["exact_reference"]["width_sd_mm"]
    assert final["width_sd_mm"] <= exact + 0.003
    assert final["width_sd_mm"] <= cut_1000["compensated"]["width_sd_mm"] + 0.003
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
    assert again["compensated"]["width_sd_mm"] == cut_1000["compensated"]["width_sd_mm"]
    assert again["compensated"]["measured"]["width_sd_mm"] == cut_1000["compensated"]["measured"]["width_sd_mm"]


@pytest.fixture
def fast_identification(monkeypatch, rig_identification):
    """The CLI identifies first; reuse the session's identification."""
    monkeypatch.setattr(scenarios, "identify_on_machine", lambda *a, **k: rig_identification)


def test_cli_cutting_json(fast_identification, capsys):
    assert machine_cli.main(["cutting", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "cutting" and doc["rpm"] == 1000
    for key in ("uncompensated", "compensated"):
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
                                  ["cutting", "--all-speeds", "--png", "x.png"]])
def test_cli_bad_flags_one_line_exit_2(argv, capsys):
    assert machine_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("planer-machine: ")
