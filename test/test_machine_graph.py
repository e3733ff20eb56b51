"""The whole machine through the ROS graph: planer-machine --graph / --processes.

Every node of Figure 1.6 runs (plant, reference, controller identified through Identify, camera,
pipeline, classifier, and for the secondary loop the runout_corrector); the figures come from
topics only.  In-process and one-process-per-node runs must agree.
"""
import json
import os
import subprocess

import pytest

pytestmark = pytest.mark.graph

ALL_KNIVES = [1, 2, 3, 4]
ORACLE = "compensated_exact_runouts_oracle"


def _run(ros_env, *args, timeout_s=600):
    proc = subprocess.run(["planer-machine", *args, "--json", "--quiet"], env=ros_env, capture_output=True, text=True,
                          timeout=timeout_s)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def _leftover_nodes():
    """Node executables of this install still running (a leak of --processes)."""
    out = subprocess.run(["pgrep", "-af", "install/[a-z_]+/lib/[a-z_]+/(spindle_plant|lqg_controller|dps_camera|"
                          "dps_pipeline|defect_classifier|runout_reference|runout_corrector)"],
                         capture_output=True, text=True).stdout
    mine = os.path.realpath(os.path.join(os.path.dirname(__file__), "..", "install"))
    return [line for line in out.splitlines() if mine in line]


@pytest.fixture(scope="module")
def cutting_runs():
    env = dict(os.environ)   # conftest set this run's ROS_DOMAIN_ID and loopback discovery
    return _run(env, "cutting", "--graph"), _run(env, "cutting", "--processes")


def test_cutting_through_the_graph_meets_table_8_8(cutting_runs):
    """runout_reference gets the dial gauge's run-outs (``compensated``: Table 8.8's bar), then the exact ones
    (the oracle: the 0.03 mm goal). Slow: the module's ``cutting_runs`` runs the cutting graph in one process,
    then one process per node paced at 0.4x real time for the camera, about a minute each."""
    from planer_bringup.cut_machine import TABLE_8_7_CUTTERHEAD
    from planer_bringup.dial_gauge import DialGauge
    measured = list(DialGauge().measure(TABLE_8_7_CUTTERHEAD, 0))
    for out in cutting_runs:
        unc, comp, oracle = out["uncompensated"], out["compensated"], out[ORACLE]
        assert set(out["nodes"]) == {"spindle_plant", "runout_reference", "lqg_controller", "dps_camera",
                                     "dps_pipeline", "defect_classifier"}
        assert out["identification"]["fit_pct"] > 90.0
        assert out["static_measurement"]["instrument"] == "dial gauge"
        assert out["static_measurement"]["measured_runout_um"] == out["reference_um"] == measured
        assert oracle["reference_um"] == list(TABLE_8_7_CUTTERHEAD.runout_um) and "oracle" in oracle["note"]
        # kinematics alone for these run-outs: about 0.40 mm, all knives visible (Table 8.8 note)
        assert unc["width_sd_mm"] == pytest.approx(0.40, abs=0.02) and unc["visible_knives"] == ALL_KNIVES
        assert comp["width_sd_mm"] <= 0.13 and comp["width_sd_mm"] <= unc["width_sd_mm"] / 4
        assert oracle["width_sd_mm"] <= 0.03                                 # the goal, with the exact run-outs
        assert oracle["width_sd_mm"] < comp["width_sd_mm"] / 4
        assert comp["controller"]["reference_revision"] < oracle["controller"]["reference_revision"]
        for o in (comp, oracle):
            assert o["visible_knives"] == ALL_KNIVES and o["marks"] == o["expected_marks"] == 12
            assert o["controller"]["saturation_count"] == 0 and o["controller"]["watchdog_trips"] == 0
        for o in (unc, comp, oracle):                                        # the camera sees the same
            assert o["measured"]["visible_knives"] == o["visible_knives"]
            assert abs(o["measured"]["width_sd_mm"] - o["width_sd_mm"]) < 0.02


def test_in_process_and_multi_process_graphs_agree(cutting_runs):
    """Both cutting graphs of ``cutting_runs`` (slow: see above) give the same widths within the camera's scatter."""
    inproc, multi = cutting_runs
    assert inproc["graph"] == "in-process" and multi["graph"] == "processes"
    for key in ("uncompensated", "compensated", ORACLE):
        a, b = inproc[key], multi[key]
        assert abs(a["width_sd_mm"] - b["width_sd_mm"]) < 0.01, key
        assert abs(a["measured"]["width_sd_mm"] - b["measured"]["width_sd_mm"]) < 0.01, key
        assert abs(a["rmax_um"] - b["rmax_um"]) < 1.0, key
        assert a["visible_knives"] == b["visible_knives"], key
        for k, w in a["mean_width_mm_per_knife"].items():
            assert w == pytest.approx(b["mean_width_mm_per_knife"][k], abs=0.02), (key, k)
    assert not _leftover_nodes()


def test_secondary_loop_node_converges_through_the_graph(ros_env):
    """Slow (passes of the whole graph until the corrector converges, about 40 s): the secondary loop closes
    through runout_corrector."""
    out = _run(ros_env, "secondary-loop", "--graph")
    assert "runout_corrector" in out["nodes"]
    passes = out["passes"]
    assert out["static_measurement"]["instrument"] == "dial gauge" and out["static_measurement"]["error_um"] == 3.0
    assert passes[0]["reference_um"] == out["static_measurement"]["measured_runout_um"]
    assert out["converged"] and len(passes) <= 5
    assert passes[0]["residual_runout_um"] > 1.0                  # the +-3 um static error is really there
    assert out["final_residual_runout_um"] <= 1.0
    # revisions go up by one per applied update, from the static reference's 1
    assert [p["revision"] for p in passes] == list(range(1, len(passes) + 1))
    exact = out["exact_reference"]["width_sd_mm"]
    # as good as the exact run-outs (the oracle) within 10 %, or 1 um where both are at the micrometre level
    # (where both are, the loop's own measured run-outs may do better than the oracle's)
    assert out["final_width_sd_mm"] <= exact + max(0.1 * exact, 0.001)


def test_secondary_loop_converges_at_1_m_s_with_the_fast_camera(ros_env):
    """1 m/s (5000 rpm, a 3 mm pitch): the 128-row strobed camera; the loop converges as at 133 mm/s.
    Slow: five passes of the graph with the camera rendering 128-row frames (about 50 s)."""
    out = _run(ros_env, "secondary-loop", "--graph", "--rpm", "5000", "--feed-mm-s", "1000")
    assert out["feed_mm_s"] == 1000.0 and out["pitch_mm"] == pytest.approx(3.0)
    assert out["camera_file"] == "camera_fast.yaml"
    passes = out["passes"]
    assert passes[0]["residual_runout_um"] > 1.0
    assert out["converged"] and len(passes) <= 5 and out["final_residual_runout_um"] <= 1.0
    exact = out["exact_reference"]["width_sd_mm"]
    assert out["final_width_sd_mm"] <= exact + max(0.1 * exact, 0.001)


def test_secondary_loop_finds_the_runouts_with_no_static_measurement(ros_env):
    """Section 8.4's other case: static run-outs missing entirely; the 5 um step limit sets the pace. Slow: four passes
    of the whole graph (about 30 s)."""
    out = _run(ros_env, "secondary-loop", "--graph", "--static-missing")
    passes = out["passes"]
    assert passes[0]["reference_um"] == [0.0, 0.0, 0.0, 0.0] and passes[0]["residual_runout_um"] == 12.0
    steps = [max(abs(a - b) for a, b in zip(p["new_reference_um"], p["reference_um"])) for p in passes[:-1]]
    assert all(s <= 5.0 + 1e-9 for s in steps)                       # LoopConfig.step_limit_um
    assert out["converged"] and len(passes) <= 5 and out["final_residual_runout_um"] <= 1.0
