"""planer-machine --realtime: flag checks, the load processes, the node set, and the JSON from a truth log.

No real-time run here (that takes tens of seconds of wall time): the truth log is synthetic, written in the
plant's .npz format.
"""
import dataclasses
import json
import math
import os
import time

import numpy as np
import pytest

from planer_bringup import machine_args, machine_cli, machine_output, realtime, realtime_evaluation
from planer_bringup.graph_runner import GraphError
from planer_bringup.machine_config import node_parameters

pytestmark = pytest.mark.unit


# ----------------------------------------------------------------------------------- flags
@pytest.mark.parametrize("argv, expected", [
    (["tracking", "--realtime"], "--realtime needs --processes"),
    (["tracking", "--graph", "--realtime"], "--realtime needs --processes"),
    (["chapter7", "--processes", "--realtime"], "--realtime runs tracking, imbalance, tracking-imbalance, cutting"),
    (["secondary-loop", "--processes", "--realtime"], "not secondary-loop"),
    (["tracking", "--processes", "--realtime", "--load", "-1"], "--load -1: expected an integer >= 0"),
    (["tracking", "--processes", "--realtime", "--horizon", "-3"], "--horizon -3: expected an integer >= 0"),
    (["tracking", "--load", "2"], "--load is for --realtime runs"),
    (["cutting", "--processes", "--horizon", "0"], "--horizon is for --realtime runs"),
    (["tracking", "--processes", "--realtime", "--load", "two"], "argument --load: invalid int value"),
    (["cutting", "--processes", "--realtime", "--preset", "appendix-b"], "cutting runs the rig preset"),
    (["tracking", "--processes", "--realtime", "--png", "t.png"], "--png draws lock-step runs"),
    (["tracking", "--processes", "--realtime", "--rt-priority", "0"], "--rt-priority 0: expected 1..99"),
    (["tracking", "--processes", "--rt-priority", "20"], "--rt-priority is for --realtime runs"),
])
def test_bad_realtime_flags_are_one_line_and_exit_2(capsys, argv, expected):
    assert machine_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("planer-machine: ")
    assert expected in err


def test_help_describes_the_realtime_flags(capsys):
    assert machine_cli.main(["--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    for text in ("--realtime", "wall clock", "--horizon H", "command horizon [samples]", "--load N",
                 "CPU-bound busy processes"):
        assert text in out


def test_a_real_time_priority_starts_the_process_as_chrt_would(monkeypatch):
    from planer_bringup import graph_runner
    spec = graph_runner.NodeSpec("plant_sim", "spindle_plant", "plant_sim.spindle_plant_node:SpindlePlantNode",
                                 {"mode": "realtime"})
    plain = spec.command()
    monkeypatch.setattr(graph_runner, "rt_prefix", lambda p: ["/usr/bin/chrt", "-r", str(p)])
    rr = dataclasses.replace(spec, rt_priority=20).command()
    assert rr == ["/usr/bin/chrt", "-r", "20", *plain]


def test_a_priority_this_machine_refuses_is_a_clear_error(monkeypatch):
    from planer_bringup import graph_runner
    with pytest.raises(GraphError, match="rt_priority = 0: expected 1..99"):
        graph_runner.rt_prefix(0)
    monkeypatch.setattr("shutil.which", lambda name: None)
    with pytest.raises(GraphError, match="no chrt"):
        graph_runner.rt_prefix(20)
    assert graph_runner.usable_rt_priority(20) == 0       # refused: the default policy


# ----------------------------------------------------------------------------------- load processes
def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_load_processes_run_inside_the_block_and_are_gone_after():
    with realtime.cpu_load(2, max_s=60.0) as pids:
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        deadline, cmdline = time.monotonic() + 5.0, b""
        while not cmdline and time.monotonic() < deadline:    # empty until the child has exec'd
            with open(f"/proc/{pids[0]}/cmdline", "rb") as f:
                cmdline = f.read()
            time.sleep(0.01)
        assert b"monotonic" in cmdline                  # the busy loop with its own deadline
    assert not any(_alive(p) for p in pids)


def test_a_load_process_ends_by_itself_at_its_deadline():
    import subprocess
    import sys
    proc = subprocess.Popen([sys.executable, "-c", realtime._BUSY.format(max_s=0.05)])
    assert proc.wait(timeout=60) == 0


def test_no_load_is_no_process_and_negative_load_is_refused():
    with realtime.cpu_load(0) as pids:
        assert pids == []
    with pytest.raises(ValueError, match="expected >= 0"):
        with realtime.cpu_load(-1):
            pass


# ----------------------------------------------------------------------------------- node set
def test_tracking_nodes_run_the_plant_in_real_time_with_a_truth_log():
    specs, ref = realtime.node_specs("tracking", 3000.0, 4, 50, "rig", "/tmp/t.npz", None)
    by = {s.executable: s.parameters for s in specs}
    assert list(by) == ["spindle_plant", "runout_reference", "lqg_controller"]
    plant, ctl, rr = by["spindle_plant"], by["lqg_controller"], by["runout_reference"]
    assert plant["mode"] == "realtime" and plant["truth_log_path"] == "/tmp/t.npz" and plant["seed"] == 4
    assert plant["knife_radii_mm"] == pytest.approx([60.0 + 1e-3 * e for e in ref.runout_um])
    assert rr["runouts_um"] == list(ref.runout_um) and rr["reference_knife"] == ref.reference_knife
    assert ctl["horizon_samples"] == 50 and "watchdog_clock" not in ctl and "knowledge_base_path" not in ctl
    assert plant.get("imbalance_mass_g", 0.0) == 0.0


def test_imbalance_nodes_have_the_735_g_mm_and_no_reference():
    specs, ref = realtime.node_specs("imbalance", 3000.0, 0, 0, "rig", "/tmp/t.npz", "/tmp/kb.yaml")
    by = {s.executable: s.parameters for s in specs}
    assert ref is None and "runout_reference" not in by
    assert by["spindle_plant"]["imbalance_mass_g"] * by["spindle_plant"]["imbalance_radius_mm"] == \
        pytest.approx(735.0)
    assert by["spindle_plant"]["knife_radii_mm"] == [60.0] * 4
    assert by["lqg_controller"]["horizon_samples"] == 0
    assert by["lqg_controller"]["knowledge_base_path"] == "/tmp/kb.yaml"


def test_cutting_nodes_leave_the_camera_out():
    specs, _ = realtime.node_specs("cutting", 1000.0, 0, 50, "rig", "/tmp/t.npz", None)
    by = {s.executable: s.parameters for s in specs}
    assert set(by) == {"spindle_plant", "runout_reference", "lqg_controller"}
    assert by["spindle_plant"]["surface_revs"] > 0 and by["spindle_plant"]["mode"] == "realtime"
    assert not any(k.startswith("lockstep_") for k in by["spindle_plant"])
    assert "watchdog_clock" not in by["lqg_controller"]


def test_cutting_reference_is_the_dial_gauge_reading_and_the_plant_keeps_the_true_runouts():
    from planer_bringup.cutting import TABLE_8_7_CUTTERHEAD, static_measurement
    head = TABLE_8_7_CUTTERHEAD
    for seed in (0, 3):
        specs, _ = realtime.node_specs("cutting", 1000.0, seed, 50, "rig", "/tmp/t.npz", None)
        by = {s.executable: s.parameters for s in specs}
        assert by["runout_reference"]["runouts_um"] == static_measurement(head, seed)["measured_runout_um"]
        assert by["runout_reference"]["runouts_um"] != list(head.runout_um)          # not the oracle
        plant = next(s for s in specs if s.executable == "spindle_plant")
        radii = node_parameters(plant.params_files, "spindle_plant")["knife_radii_mm"]   # the machine's file
        assert radii == pytest.approx([60.0 + 1e-3 * e for e in head.runout_um])


# ----------------------------------------------------------------------------------- JSON from a truth log
RPM = 3000.0
DEADLINE = {"samples": 20000, "fresh": 19000, "predicted": 800, "held": 150, "zero": 50,
            "driver_watchdog_trips": 2, "late": 900, "skipped": 3, "stale_commands": 1,
            "latency_p50_us": 310.0, "latency_p99_us": 2400.0}


def _write_truth(path, first_index: int, periods: int, cutterhead):
    """A plant truth log: 10 rows per 1 ms control period, the spindle at RPM, cutterhead_um = f(angle, index)."""
    rows = np.arange(periods * 10)
    t = 1e-4 * (first_index * 10 + rows)
    turns = t * RPM / 60.0
    angle = 2 * math.pi * (turns % 1.0)
    index = first_index + rows // 10
    np.savez(path, sample_index=index.astype(np.int64), time_s=t, true_angle_rad=angle,
             revolution=np.floor(turns).astype(np.int64), cutterhead_um=cutterhead(angle, index),
             voltage_v=np.full(t.size, 12.5), deadline_json=np.array(json.dumps(DEADLINE)))


def test_tracking_json_from_a_truth_log(tmp_path):
    from spindle_control.reference import CUTTERHEAD_RATIO, ReferenceProfile, table_8_1_reference
    ref = table_8_1_reference(RPM)
    prof = ReferenceProfile(ref, RPM)
    measure = (5000, 402)
    # exact tracking inside the measure window, 10 % short of every pulse outside it
    path = tmp_path / "truth.npz"
    _write_truth(path, 1000, 6000, lambda a, i: prof.evaluate_um(a) * CUTTERHEAD_RATIO
                 * np.where((i >= measure[0]) & (i < sum(measure)), 1.0, 0.9))
    out = realtime_evaluation.evaluate("tracking", str(path), {"measure": measure}, ref)
    assert out["average_error_pct"] < 1.0 and out["efficiency_pct"] > 99.0
    assert out["revolutions_measured"] >= 18
    assert out["windows"] == {"measure": {"first_sample": 5000, "periods": 402}}
    shifted = realtime_evaluation.evaluate("tracking", str(path), {"measure": (2000, 402)}, ref)
    assert shifted["average_error_pct"] == pytest.approx(10.0, abs=1.0)
    plant = out.pop("_plant_counters")
    d = realtime_evaluation.deadline_block(plant, {"watchdog_trips": 3, "rearms": 3})
    assert d["watchdog_trips"] == 5 and d["driver_watchdog_trips"] == 2 and d["controller_watchdog_trips"] == 3
    assert d["predicted_fraction"] == pytest.approx(0.04) and d["zero_fraction"] == pytest.approx(0.0025)
    assert (d["late"], d["skipped"], d["rearms"], d["latency_p99_us"]) == (900, 3, 3, 2400.0)
    doc = {"scenario": "tracking", "rpm": RPM, "preset": "rig", "horizon_samples": 50, "load_processes": 2,
           **out, "deadline": d}
    line = machine_output.realtime_summary(machine_args.parser().parse_args(
        ["tracking", "--processes", "--realtime"]), doc)
    assert "real time" in line and "predicted 800" in line and "watchdog trips 5 (driver 2, controller 3)" in line
    json.dumps(machine_output.clean(doc))


def test_imbalance_reduction_from_the_two_windows(tmp_path):
    path = tmp_path / "truth.npz"
    _write_truth(path, 0, 4000, lambda a, i: np.where(i < 2000, 4.0, 1.0) * np.sin(a))
    out = realtime_evaluation.evaluate("imbalance", str(path), {"uncontrolled": (500, 402), "controlled": (2500, 402)})
    assert out["uncontrolled_amplitude_um"] == pytest.approx(4.0, rel=0.02)
    assert out["controlled_amplitude_um"] == pytest.approx(1.0, rel=0.02)
    assert out["reduction_pct"] == pytest.approx(75.0, abs=1.0)


def test_a_window_the_log_no_longer_holds_is_named(tmp_path):
    path = tmp_path / "truth.npz"
    _write_truth(path, 1000, 500, lambda a, i: 0 * a)
    with pytest.raises(GraphError, match="holds 100 of the 402 periods from sample 1400"):
        realtime_evaluation.evaluate("tracking-imbalance", str(path), {"measure": (1400, 402)},
                          realtime._reference("tracking", RPM))
    assert os.path.exists(path)
