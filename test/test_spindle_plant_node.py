"""spindle_plant over real DDS: lock-step determinism, the passive cut, command safety, parameters, replay."""
import math
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, SpindleSample, SurfaceProfile
from planer_tools import contract
from plant_sim import ecat
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.replay import write_log
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode

pytestmark = pytest.mark.graph


class Recorder(Node):
    """Collects samples, profiles and diagnostics from the plant's topics."""

    def __init__(self, context, name="recorder"):
        super().__init__(name, context=context)
        self.samples, self.profiles, self.diagnostics = [], [], []
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self.samples.append,
                                 contract.with_depth(contract.CONTROL_STREAM, 5000))   # loses nothing under load
        self.create_subscription(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self.profiles.append,
                                 contract.GROUND_TRUTH_STREAM)    # cuts done off the loop arrive in bursts
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self.diagnostics.append, 10)


def _plant(context, **params):
    return SpindlePlantNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def _run_lockstep(ros_context, spin_nodes, wait_for, samples, **params):
    plant = _plant(ros_context, max_samples=samples, **params)
    recorder = Recorder(ros_context)
    spinner = spin_nodes(plant, ZeroControllerNode(context=ros_context), recorder)
    wait_for(lambda: plant.finished and len(recorder.samples) >= samples, timeout_s=60, what="lock-step run")
    return plant, recorder, spinner


def _eddy(samples):
    return [(s.sample_index, s.encoder_count, s.index_seen, s.eddy_a_um, s.eddy_b_um) for s in samples]


def test_lockstep_runs_are_bit_identical_with_the_same_seed(ros_context, spin_nodes, wait_for):
    runs = []
    for _ in range(2):
        plant, rec, spinner = _run_lockstep(ros_context, spin_nodes, wait_for, 600, seed=11, surface_revs=0)
        runs.append(_eddy(rec.samples))
        assert plant.missed == 0 and plant.stale_commands == 0
        spinner.stop()                       # destroys the nodes: the driver's counters outlive it
        assert plant.core is None and plant.counters()["samples_published"] == 600
        assert plant.deadline_counters()["samples"] == 600
    assert runs[0] == runs[1]
    assert [s[0] for s in runs[0]] == list(range(600))
    plant, rec, _ = _run_lockstep(ros_context, spin_nodes, wait_for, 600, seed=12, surface_revs=0)
    assert _eddy(rec.samples) != runs[0]  # the seed really drives the noise


def test_zero_input_without_imbalance_cuts_exactly_the_surface_simulator_profile(ros_context, spin_nodes, wait_for):
    radii = [60.0, 59.988, 59.998, 60.001]
    counts = [60, 560, 1060, 1560]
    plant, rec, _ = _run_lockstep(ros_context, spin_nodes, wait_for, 1200, residual_imbalance=False,
                                  knife_radii_mm=radii, knife_positions_counts=counts, rpm=1000.0,
                                  feed_speed_mm_s=133.0, surface_revs=3, surface_spacing_mm=0.005)
    wait_for(lambda: rec.profiles, what="a ground-truth profile")
    got = rec.profiles[0]
    assert got.source == SurfaceProfile.SOURCE_GROUND_TRUTH and not got.normalised
    params = ecat.CuttingParams(tuple(radii), 133.0, 1000.0)
    angles = [2 * math.pi * (c - counts[0]) / 2000 for c in counts]
    expected = ecat.simulate_surface(params, revs=3, knife_angles_rad=angles)
    _, heights = ecat.resample_uniform(expected, 0.005)
    assert len(got.heights) == len(heights) and np.all(np.isfinite(got.heights))
    np.testing.assert_allclose(got.heights, heights, rtol=0, atol=1e-9)
    assert got.params.knife_radii_mm.tolist() == radii
    assert got.sample_spacing_mm == 0.005


class BadCommander(Node):
    """Answers every sample with NaN or far out-of-range voltages."""

    def __init__(self, context):
        super().__init__("bad_commander", context=context)
        self.pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._answer, contract.CONTROL_STREAM)

    def _answer(self, s):
        values = [(math.nan, 0.0), (400.0, -400.0), (0.0, math.inf), (10.0, -10.0)]
        b, d = values[s.sample_index % 4]
        self.pub.publish(ActuatorCommand(sample_index=s.sample_index, voltage_b_v=b, voltage_d_v=d,
                                         commander=self.get_fully_qualified_name()))


def test_nan_and_out_of_range_commands_are_clamped_counted_and_reported(ros_context, spin_nodes, wait_for):
    plant = _plant(ros_context, max_samples=2400, surface_revs=0)
    rec = Recorder(ros_context)
    spin_nodes(plant, BadCommander(ros_context), rec)
    wait_for(lambda: plant.finished, timeout_s=60, what="run with bad commands")
    c = plant.counters()
    assert c["nonfinite_commands"] >= 2 * 599   # NaN on B every 4th, inf on D every 4th
    assert c["clamped_commands"] >= 599          # 400 / -400 V
    r = plant.machine.last_reading
    assert abs(r.applied_voltage_b_v) <= 150.0 and abs(r.applied_voltage_d_v) <= 150.0
    assert all(math.isfinite(s.eddy_a_um) and math.isfinite(s.eddy_b_um) for s in rec.samples)
    wait_for(lambda: rec.diagnostics, timeout_s=3, what="diagnostics")
    status = rec.diagnostics[-1].status[0]
    assert status.level == status.WARN and "clamped" in status.message


def test_out_of_order_and_duplicate_commands_are_never_applied(ros_context, spin_nodes, wait_for):
    plant = _plant(ros_context, surface_revs=0, lockstep_timeout_s=0.02)
    node = Node("reorder", context=ros_context)
    pub = node.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
    seen = []
    node.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, seen.append, contract.CONTROL_STREAM)
    spin_nodes(plant, node)
    wait_for(lambda: seen, what="first sample")
    pub.publish(ActuatorCommand(sample_index=seen[0].sample_index + 5, voltage_d_v=100.0,  # from the future
                                commander="/reorder"))
    wait_for(lambda: plant.stale_commands >= 1, what="stale command counted")
    wait_for(lambda: plant.missed >= 1, what="lock-step timeout counted")
    assert plant.machine.last_reading.applied_voltage_d_v == 0.0


def test_a_delivered_command_is_applied_even_when_the_timeout_timer_runs_first(ros_context, wait_for):
    # A process stalled past the lock-step timeout wakes with both the command and the timer ready;
    # whichever the executor dispatches first, the command that arrived is the one applied.
    plant = _plant(ros_context, surface_revs=0, lockstep_timeout_s=0.05)
    node = Node("stalled", context=ros_context)
    pub = node.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
    wait_for(lambda: plant.count_publishers(contract.ACTUATOR_COMMAND) == 1, what="command publisher discovered")
    plant.core.publish_sample()
    pub.publish(ActuatorCommand(sample_index=0, voltage_d_v=7.0, commander="/stalled"))
    time.sleep(0.2)                          # delivered, not dispatched; the timeout has long passed
    plant._on_lockstep_watchdog()
    assert plant.missed == 0 and plant.sample_index == 1
    assert plant.machine.last_reading.applied_voltage_d_v == 7.0
    plant._on_lockstep_watchdog()            # sample 1 is fresh: nothing to time out yet
    assert plant.missed == 0 and plant.sample_index == 1
    time.sleep(0.2)                          # a stall: the timeout waits one more check, then counts
    plant._on_lockstep_watchdog()
    assert plant.missed == 0 and plant.sample_index == 1
    plant._on_lockstep_watchdog()
    assert plant.missed == 1 and plant.sample_index == 2
    node.destroy_node()
    plant.destroy_node()


@pytest.mark.realtime
def test_realtime_mode_counts_missed_deadlines_without_a_controller(ros_context, spin_nodes, wait_for):
    plant = _plant(ros_context, mode="realtime", max_samples=200, surface_revs=0)
    spin_nodes(plant)
    wait_for(lambda: plant.finished, timeout_s=10, what="real-time run")
    # every period that closed found no answer: the 199 between the 200 published samples, and any the
    # node skipped publishing because a stall of the loaded machine left it too far behind
    assert plant.samples_published == 200
    assert plant.missed == 199 + plant.skipped_samples


def test_a_realtime_plant_gives_the_switch_interval_back_when_it_is_destroyed(ros_context):
    """The loop's 0.2 ms thread switch interval is process-wide: an in-process graph or test must not leave
    every later thread hand-off of the process at 0.2 ms."""
    before = sys.getswitchinterval()
    plant = _plant(ros_context, mode="realtime", max_samples=10, surface_revs=0)
    assert sys.getswitchinterval() == pytest.approx(2e-4, abs=2e-6)        # period / 5 at 1 kHz
    plant.destroy_node()
    assert sys.getswitchinterval() == pytest.approx(before, abs=2e-6)


@pytest.mark.parametrize("args, expected", [
    (["-p", "rpm:=-100.0"], "rpm"),
    (["-p", "knife_radii_mm:=[60.0, 60.0]"], "knife_positions_counts"),
    (["-p", "imbalance_mass_g:=21.0", "-p", "imbalance_radius_mm:=0.0"], "radius_mm"),
    (["-p", "imbalance_radius_mm:=-3.0"], "imbalance_radius_mm"),
    (["-p", "preset:=rigg"], "preset"),
    (["-p", "mode:=fast"], "mode"),
    (["-p", "probe_oversampling:=3"], "probe_oversampling = 3: expected 0 (all sub-steps) or one of [1, 2, 5, 10]"),
    (["-p", "preset:=appendix-b", "-p", "probe_oversampling:=10"], "probe_oversampling = 10: expected 0 (all "
                                                                     "sub-steps) or one of [1]"),
    (["-p", "preset:=family", "-p", "plant_seed:=-1"], "plant_seed = -1"),
])
def test_bad_parameters_are_refused_at_start_with_one_line(args, expected, ros_env):
    out = subprocess.run(["spindle_plant", "--ros-args", *args], env=ros_env, capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], out.stderr


def _recorded_log(tmp_path, samples, **config):
    """A log of the simulated plant at 0 V (what a rig driver would have recorded) and its readings."""
    machine = SimulatedSpindle(SpindleConfig(**config), seed=3)
    readings = [machine.last_reading] + [machine.step(0.0, 0.0) for _ in range(samples - 1)]
    log = tmp_path / "log.csv"
    write_log(log, readings)
    return log, readings


def test_replay_driver_plays_a_log_through_the_same_topic(ros_context, spin_nodes, wait_for, tmp_path, ros_env):
    log, readings = _recorded_log(tmp_path, 300)
    rec = Recorder(ros_context)
    spin_nodes(rec)
    proc = subprocess.run(["replay", "--ros-args", "-p", f"log_path:={log}", "-p", "rate_factor:=2.0",
                           "-p", "wait_for_subscribers:=1"],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    wait_for(lambda: len(rec.samples) >= 300, what="replayed samples")
    assert [s.eddy_a_um for s in rec.samples] == [r.eddy_a_um for r in readings]
    assert [s.index_seen for s in rec.samples] == [r.index_seen for r in readings]
    assert all(math.isnan(s.angle_rad) for s in rec.samples if not s.index_seen)


def test_replay_loop_is_one_continuing_stream(ros_context, spin_nodes, wait_for, tmp_path, ros_env):
    """Looped playback keeps the contract: sample_index +1 per sample, stamps and revolutions forward."""
    log, readings = _recorded_log(tmp_path, 100, rpm=3000.0)
    rec = Recorder(ros_context)
    spin_nodes(rec)
    proc = subprocess.Popen(["replay", "--ros-args", "-p", f"log_path:={log}", "-p", "rate_factor:=4.0",
                             "-p", "loop:=true", "-p", "wait_for_subscribers:=1"], env=ros_env)
    try:
        wait_for(lambda: len(rec.samples) >= 250, what="two and a half passes")
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    s = rec.samples[:250]
    assert [m.sample_index for m in s] == list(range(250))
    t = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in s]
    assert {m.header.frame_id for m in s} == {"sensor"}      # planer_tools.frames.SENSOR
    assert all(b > a for a, b in zip(t, t[1:])) and all(m.period_s > 0 for m in s[1:])
    seen = [m.revolution for m in s if m.index_seen]
    assert all(b >= a for a, b in zip(seen, seen[1:])) and seen[-1] > max(r.revolution for r in readings)
    assert [m.eddy_a_um for m in s[100:200]] == [r.eddy_a_um for r in readings]


def test_planer_record_writes_a_log_that_replay_reads(ros_context, spin_nodes, wait_for, tmp_path, ros_env):
    """Record the live stream (here the simulated plant, on a rig its driver) in the replay format."""
    from plant_sim.replay import read_log
    from plant_sim.zero_controller_node import ZeroControllerNode
    out = tmp_path / "recorded.csv"
    recorder = subprocess.Popen(["planer-record-csv", str(out), "--count", "300"], env=ros_env,
                                stderr=subprocess.PIPE, text=True)
    try:
        plant = _plant(ros_context, rpm=3000.0, surface_revs=0, lockstep_max_speed=1.0)
        wait_for(lambda: plant.sample_pub.get_subscription_count() >= 1, what="planer-record-csv subscribed")
        spin_nodes(plant, ZeroControllerNode(context=ros_context))
        _, err = recorder.communicate(timeout=60)
    finally:
        recorder.kill()
    match = re.search(r"wrote 300 samples to .* \((\d+) gaps in sample_index", err)
    assert recorder.returncode == 0 and match, err
    log = read_log(out)          # the replay driver's own validation (format, time order, values)
    assert len(log) == 300 and any(s.index_seen for s in log)
    steps = [b.time_s - a.time_s for a, b in zip(log, log[1:])]
    assert all(dt > 0 for dt in steps)
    # a sample lost on the way (reliable only within the publisher's keep-last history) is a 2 ms step
    assert sum(dt > 1.5e-3 for dt in steps) == int(match.group(1))
    assert {s.spindle_speed_rpm for s in log} == {3000.0}


def test_replay_refuses_a_corrupt_log_with_one_line(tmp_path, ros_env):
    log = tmp_path / "bad.csv"
    log.write_text("time_s,encoder_count,index_seen,eddy_a_um,eddy_b_um,spindle_speed_rpm\n"
                   "0.000,5,0,0.1,0.2,3000\n0.001,6,0,nan,0.2,3000\n")
    out = subprocess.run(["replay", "--ros-args", "-p", f"log_path:={log}"], env=ros_env, capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.csv:3" in lines[0] and "NaN" in lines[0]


class StoppingCommander(Node):
    """Answers the first `answers` samples with +-100 V, then falls silent (a dead controller)."""

    def __init__(self, context, answers):
        super().__init__("stopping_commander", context=context)
        self.left = answers
        self.pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._answer, contract.CONTROL_STREAM)

    def _answer(self, s):
        if self.left > 0:
            self.left -= 1
            self.pub.publish(ActuatorCommand(sample_index=s.sample_index, voltage_b_v=-100.0, voltage_d_v=100.0,
                                             commander=self.get_fully_qualified_name()))


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_actuators_fall_to_0_v_within_5_periods_when_commands_stop(mode, ros_context, spin_nodes, wait_for):
    plant = _plant(ros_context, mode=mode, surface_revs=0, lockstep_timeout_s=0.01)
    applied = []
    plant_step = plant.machine.step

    def step(vb, vd, *args, **kwargs):
        applied.append((vb, vd))
        return plant_step(vb, vd, *args, **kwargs)
    plant.machine.step = step   # observe what the plant integrates, sample by sample
    commander = StoppingCommander(ros_context, 50)
    spin_nodes(plant, commander)

    def last_live():
        return max((i for i, v in enumerate(applied) if v == (-100.0, 100.0)), default=len(applied))

    # a stall of the loaded machine while the commander still answers is a safe stop too (then recovered),
    # so wait for the silence after the last answer rather than for an exact count of stops
    wait_for(lambda: commander.left == 0 and plant.safe_stops >= 1 and len(applied) > last_live() + 20,
             timeout_s=20, what="safe stop")
    last_live = last_live()
    assert applied[last_live + 5:] and all(v == (0.0, 0.0) for v in applied[last_live + 5:])
    assert len([v for v in applied[last_live + 1:] if v != (0.0, 0.0)]) <= 4


@pytest.mark.realtime
def test_realtime_mode_cuts_the_surface_off_the_control_loop(ros_context, spin_nodes, wait_for):
    plant = _plant(ros_context, mode="realtime", max_samples=1500, surface_revs=3)
    rec = Recorder(ros_context)
    spin_nodes(plant, ZeroControllerNode(context=ros_context), rec)
    wait_for(lambda: plant.finished and len(rec.profiles) >= 20, timeout_s=30, what="real-time profiles")
    assert all(np.all(np.isfinite(p.heights)) for p in rec.profiles)
    # the cut runs in a worker process, not in the loop's thread (how many deadlines that saves is for the
    # benchmarks: a count of misses here depends on the machine's load)
    assert plant._cutter is not None and plant.samples_published == 1500


@pytest.mark.parametrize("params, n", [({}, 10), ({"preset": "family", "plant_seed": 3, "probe_oversampling": 5}, 5),
                                       ({"probe_oversampling": 1}, 0)])
def test_samples_carry_the_probe_readings_within_the_period(ros_context, spin_nodes, wait_for, params, n):
    plant, rec, _ = _run_lockstep(ros_context, spin_nodes, wait_for, 200, surface_revs=0, **params)
    s = rec.samples[:200]
    assert [m.sample_index for m in s] == list(range(200))
    assert len(s[0].eddy_a_sub_um) == 0 == len(s[0].eddy_b_sub_um)            # sample 0 closes no period
    assert all(len(m.eddy_a_sub_um) == n == len(m.eddy_b_sub_um) for m in s[1:])
    if n:
        assert all((m.eddy_a_sub_um[-1], m.eddy_b_sub_um[-1]) == (m.eddy_a_um, m.eddy_b_um) for m in s[1:])
        assert len({v for m in s[1:] for v in m.eddy_a_sub_um[:-1]}) > 10
