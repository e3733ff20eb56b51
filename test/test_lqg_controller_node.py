"""lqg_controller over real DDS: identification on demand, tracking, and every safety behaviour."""
import math
import time

import pytest
from action_msgs.msg import GoalStatus
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, ControllerStatus, RunoutReference, SpindleSample
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.controller_io import Mode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode

pytestmark = pytest.mark.graph


def _params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


class Probe(Node):
    """Watches commands and status; can publish samples and references of its own."""

    def __init__(self, context, name="probe"):
        super().__init__(name, context=context)
        self.commands, self.statuses = [], []
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self.commands.append,
                                 contract.CONTROL_STREAM)
        self.create_subscription(ControllerStatus, contract.CONTROLLER_STATUS, self.statuses.append, contract.RESULTS)
        self.sample_pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.ref_pub = self.create_publisher(RunoutReference, contract.RUNOUT_REFERENCE, contract.LATCHED)


def test_identify_then_track_the_static_reference_in_the_loop(ros_context, spin_nodes, wait_for, identify_call):
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=_params(rpm=1000.0, surface_revs=0))
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=_params(rpm=1000.0, watchdog_clock="none"))
    ref = RunoutReferenceNode(context=ros_context)
    probe = Probe(ros_context)
    spin_nodes(plant, ctl, ref, probe)
    call = identify_call(probe)
    wait_for(call.ready, what="Identify action")
    call.send()
    wait_for(call.done, timeout_s=120, what="identification")
    res = call.result()
    assert res.success, res.message
    assert call.status == GoalStatus.STATUS_SUCCEEDED
    phases = [f.phase_name for f in call.feedback]
    assert phases[0] == "waiting" and [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p] == \
        ["waiting", "sweep", "fit", "re-tune"], phases
    sweep = [f.progress for f in call.feedback if f.phase_name == "sweep"]
    assert len(sweep) >= 50 and sweep == sorted(sweep) and sweep[-1] > 0.95
    assert res.model_order in (2, 4, 6) and res.fit_pct > 90.0 and res.gain_revision >= 1
    start = plant.samples_published
    wait_for(lambda: plant.samples_published > start + 8000, timeout_s=120, what="8 s of tracking")
    status = ctl.controller.status()
    assert status.mode is Mode.TRACKING and status.reference_revision == 1 and status.index_seen
    assert status.rms_tracking_error_um < 1.5   # of a 12 um peak-to-peak run-out reference
    volts = [c.voltage_d_v for c in probe.commands]
    assert max(abs(v) for v in volts) <= 150.0
    assert max(abs(b - a) for a, b in zip(volts, volts[1:])) <= 100.0 + 1e-9   # slew limit, 1e5 V/s at 1 kHz
    assert plant.missed == 0
    wait_for(lambda: probe.statuses and probe.statuses[-1].mode == ControllerStatus.MODE_TRACKING,
             what="status at 10 Hz")


def _sample(k, count=None, index_seen=True, a=0.0, b=0.0):
    return SpindleSample(sample_index=k, period_s=1e-3, encoder_count=(k * 33) % 2000 if count is None else count,
                         index_seen=index_seen, angle_rad=0.0, eddy_a_um=a, eddy_b_um=b, spindle_speed_rpm=1000.0)


def _answered(probe, index: int) -> bool:
    return bool(probe.commands) and probe.commands[-1].sample_index == index


@pytest.mark.realtime
def test_watchdog_zero_volts_and_fault_when_samples_stop(ros_context, spin_nodes, wait_for):
    from planer_bringup.scenarios import appendix_b_model
    ctl = LqgControllerNode(context=ros_context)
    ctl.controller.set_model(appendix_b_model())   # tracking: the watchdog guards a live loop
    probe = Probe(ros_context)
    spin_nodes(ctl, probe)
    wait_for(lambda: probe.sample_pub.get_subscription_count() > 0, what="controller subscription")
    for k in range(20):
        probe.sample_pub.publish(_sample(k))
        time.sleep(1e-3)
    # samples that queued up are caught up (estimator only) and only the newest is answered
    wait_for(lambda: _answered(probe, 19), what="the answer to sample 19")
    stopped = time.monotonic()
    wait_for(lambda: ctl.controller.status().mode is Mode.FAULT, timeout_s=2, what="watchdog fault")
    assert time.monotonic() - stopped < 0.5
    assert "watchdog" in ctl.controller.status().fault_reason
    probe.sample_pub.publish(_sample(20))
    wait_for(lambda: _answered(probe, 20), what="answer after the fault")
    assert probe.commands[-1].voltage_b_v == 0.0 and probe.commands[-1].voltage_d_v == 0.0
    assert ctl.controller.status().watchdog_trips == 1


@pytest.mark.parametrize("change, reason", [
    (dict(runout_um=[0.0, math.nan, -2.0, 1.0]), "NaN"),
    (dict(runout_um=[0.0, -12.0, -2.0], knife_position_counts=[60, 560, 1060]), "knife count"),
    (dict(runout_um=[0.0, -150.0, -2.0, 1.0]), "reach"),
    (dict(runout_um=[0.0, -500.0, -2.0, 1.0]), "within +-200 um"),
])
def test_bad_references_are_refused_and_the_last_good_kept(change, reason, ros_context, spin_nodes, wait_for):
    ref_node = RunoutReferenceNode(context=ros_context)
    ctl = LqgControllerNode(context=ros_context,
                            parameter_overrides=_params(reference_publishers=["runout_reference", "rogue"]))
    from planer_bringup.scenarios import appendix_b_model
    ctl.controller.set_model(appendix_b_model())
    probe = Probe(ros_context, "rogue")
    spin_nodes(ref_node, ctl, probe)
    wait_for(lambda: ctl.controller.status().rejected_references == 0 and
             (ctl.controller.reference is not None or ctl.controller.pending_reference is not None),
             what="good reference")
    bad = RunoutReference(revision=2, runout_um=[0.0, -12.0, -2.0, 1.0], knife_position_counts=[60, 560, 1060, 1560],
                          pulse_shape=RunoutReference.SHAPE_TRAPEZOIDAL, pulse_width_fraction=0.5,
                          publisher="/rogue")
    for k, v in change.items():  # noqa: B007
        setattr(bad, k, v)
    probe.ref_pub.publish(bad)
    wait_for(lambda: ctl.controller.status().rejected_references == 1, what="refusal")
    status = ctl.controller.status()
    assert reason in status.fault_reason
    kept = ctl.controller.reference or ctl.controller.pending_reference
    assert kept.revision == 1


def test_references_from_unknown_publishers_are_refused_counted_and_the_last_good_kept(ros_context, spin_nodes,
                                                                                      wait_for):
    """Defaults: only runout_reference and runout_corrector; a rogue naming itself, one naming nobody and one
    naming a node that is not on the graph are each refused and counted under the name they give."""
    ref_node = RunoutReferenceNode(context=ros_context)
    ctl = LqgControllerNode(context=ros_context)
    from planer_bringup.scenarios import appendix_b_model
    ctl.controller.set_model(appendix_b_model())
    probe = Probe(ros_context, "rogue_publisher")
    spin_nodes(ref_node, ctl, probe)
    wait_for(lambda: ctl.controller.reference is not None or ctl.controller.pending_reference is not None,
             what="the good reference from runout_reference")
    rogue = dict(revision=7, runout_um=[0.0, 5.0, 0.0, 0.0], knife_position_counts=[60, 560, 1060, 1560],
                 pulse_width_fraction=0.5)
    probe.ref_pub.publish(RunoutReference(**rogue, publisher="/rogue_publisher"))
    wait_for(lambda: ctl.controller.status().rejected_references == 1, what="refusal of the rogue")
    assert "from /rogue_publisher, not an allowed publisher" in ctl.controller.status().fault_reason
    probe.ref_pub.publish(RunoutReference(**rogue))
    wait_for(lambda: ctl.controller.status().rejected_references == 2, what="refusal of an unnamed one")
    assert "names no publisher" in ctl.controller.status().fault_reason
    probe.ref_pub.publish(RunoutReference(**rogue, publisher="/elsewhere/runout_corrector"))
    wait_for(lambda: ctl.controller.status().rejected_references == 3, timeout_s=5, what="refusal of a ghost")
    assert "name not on the graph" in ctl.controller.status().fault_reason
    assert ctl.refused_reference_sources == {"/rogue_publisher": 1, "<unnamed>": 1, "/elsewhere/runout_corrector": 1}
    kept = ctl.controller.reference or ctl.controller.pending_reference
    assert kept.revision == 1 and kept.runout_um == (0.0, -12.0, -2.0, 1.0)


def test_restarted_controller_recovers_the_latched_reference(ros_context, spin_nodes, wait_for):
    ref_node = RunoutReferenceNode(context=ros_context, parameter_overrides=_params(first_revision=5))
    first = LqgControllerNode(context=ros_context)
    spinner = spin_nodes(ref_node, first)
    wait_for(lambda: first.controller.reference is not None or first.controller.pending_reference is not None,
             what="first controller's reference")
    spinner.stop()   # the controller dies (its node is destroyed) ...
    ref_node = RunoutReferenceNode(context=ros_context, parameter_overrides=_params(first_revision=5))
    second = LqgControllerNode(context=ros_context)   # ... and a new one starts later
    spin_nodes(ref_node, second)
    wait_for(lambda: (second.controller.reference or second.controller.pending_reference) is not None,
             what="restarted controller's reference")
    got = second.controller.reference or second.controller.pending_reference
    assert got.revision == 5 and got.runout_um == (0.0, -12.0, -2.0, 1.0)
    assert second.controller.status().mode is not Mode.TRACKING or second.controller.status().index_seen


def test_bad_controller_parameters_are_refused_at_start(ros_env):
    import subprocess
    out = subprocess.run(["lqg_controller", "--ros-args", "-p", "voltage_limit_v:=400.0"], env=ros_env,
                         capture_output=True, text=True, timeout=30)
    assert out.returncode != 0
    assert "voltage_limit_v" in out.stderr


def test_operator_commands_identify_and_change_parameters(ros_context, spin_nodes, wait_for, ros_env):
    """planer-identify and planer-param, run as an operator runs them (subprocesses, no ros2 CLI)."""
    import subprocess
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=_params(rpm=1000.0, surface_revs=0))
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=_params(rpm=1000.0, watchdog_clock="none"))
    spin_nodes(plant, ctl)

    def run(*argv, timeout=180):
        return subprocess.run(list(argv), env=ros_env, capture_output=True, text=True, timeout=timeout)

    out = run("planer-identify")
    assert out.returncode == 0, out.stderr
    fields = dict(line.split(": ", 1) for line in out.stdout.strip().splitlines())
    assert fields["success"] == "True" and float(fields["fit_pct"]) > 90.0 and int(fields["gain_revision"]) >= 1
    assert run("planer-param", "set", "lqg_controller", "voltage_limit_v", "100.0").returncode == 0
    got = run("planer-param", "get", "lqg_controller", "voltage_limit_v")
    assert got.returncode == 0 and float(got.stdout) == 100.0
    refused = run("planer-param", "set", "lqg_controller", "voltage_limit_v", "400.0")
    assert refused.returncode == 2 and refused.stderr.startswith("planer-param: refused")
    fixed = run("planer-param", "set", "lqg_controller", "alpha", "2.0")
    assert fixed.returncode == 2 and "read at start only" in fixed.stderr
    assert run("planer-param", "get", "no_such_node", "x", "--timeout-s", "1").returncode == 2
    misspelt = run("planer-param", "set", "lqg_controller", "voltage_limt_v", "100.0")
    assert misspelt.returncode == 2 and "has no parameter 'voltage_limt_v'" in misspelt.stderr, misspelt.stderr
    assert "voltage_limit_v" in misspelt.stderr.split("known:", 1)[1]   # the names it does have


@pytest.mark.parametrize("clock, trips", [("plant", False), ("wall", True)])
def test_the_watchdog_follows_a_lockstep_plant_that_waits(clock, trips, ros_context, spin_nodes, wait_for):
    """A lock-step plant paced at 0.05x real time leaves 20 ms between samples: no fault when the watchdog
    follows the plant's clock (the default), a trip when forced to the wall clock (without a command horizon,
    whose 50 ms would cover the 20 ms)."""
    from planer_bringup.scenarios import appendix_b_model
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=_params(surface_revs=0, lockstep_max_speed=0.05))
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=_params(watchdog_clock=clock, horizon_samples=0))
    ctl.controller.set_model(appendix_b_model())   # tracking: the watchdog guards a live loop
    spin_nodes(plant)
    spin_nodes(ctl)          # an executor of its own: the plant's pacing sleep must not hold the watchdog up
    if clock == "plant":
        wait_for(lambda: list(ctl._plant_modes.values()) == ["lockstep"], what="the plant's mode")
    wait_for(lambda: ctl.commands >= 40, timeout_s=10, what="40 answered samples")
    status = ctl.controller.status()
    assert (status.watchdog_trips > 0) == trips, status.last_fault_reason
    assert clock == "wall" or status.mode is Mode.TRACKING


@pytest.mark.realtime
def test_a_realtime_plant_that_stops_sending_trips_the_default_watchdog(ros_context, spin_nodes, wait_for):
    from planer_bringup.scenarios import appendix_b_model
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=_params(surface_revs=0, mode="realtime",
                                                                             max_samples=600))
    ctl = LqgControllerNode(context=ros_context)
    ctl.controller.set_model(appendix_b_model())
    spin_nodes(plant, ctl)
    wait_for(lambda: list(ctl._plant_modes.values()) == ["realtime"], what="the plant's mode")
    wait_for(lambda: plant.finished, timeout_s=10, what="600 samples")
    stopped = time.monotonic()
    wait_for(lambda: ctl.controller.status().mode is Mode.FAULT, timeout_s=2, what="watchdog fault")
    assert time.monotonic() - stopped < 0.5 and "watchdog" in ctl.controller.status().fault_reason


@pytest.mark.realtime
def test_an_aborted_sweep_answers_at_once_with_the_reason(ros_context, spin_nodes, wait_for, identify_call):
    ctl = LqgControllerNode(context=ros_context)       # the probe has no 'mode': a real-time source
    probe = Probe(ros_context)
    spin_nodes(ctl, probe)
    call = identify_call(probe)
    wait_for(lambda: probe.sample_pub.get_subscription_count() > 0 and call.ready(),
             what="controller subscription and action")
    future = call.send()
    k = 0
    while ctl.controller.mode is not Mode.IDENTIFYING and k < 2000:   # samples until the sweep has started
        probe.sample_pub.publish(_sample(k))
        k += 1
        time.sleep(1e-3)
    assert ctl.controller.mode is Mode.IDENTIFYING
    stopped = time.monotonic()                  # the samples stop: the watchdog aborts the sweep
    wait_for(future.done, timeout_s=5, what="the Identify answer")
    assert time.monotonic() - stopped < 1.0
    res = future.result()
    assert not res.success and res.message.startswith("identification aborted: watchdog: no sample"), res.message
    again = identify_call(probe)
    wait_for(again.ready, what="Identify action for a second client")
    again.send()
    while not again.done() and k < 5000:        # the request is taken at the next sample
        k += 1
        probe.sample_pub.publish(_sample(k))
        time.sleep(1e-3)
    assert again.done(), "no answer to the second call"
    message = again.result().message
    assert message.startswith("identification refused: controller in fault (watchdog") and \
        message.count("identification") == 1, message


@pytest.mark.realtime
def test_sigterm_stops_the_controller_at_once_with_an_identify_call_in_flight(ros_env):
    import signal
    import subprocess
    plant = subprocess.Popen(["spindle_plant", "--ros-args", "-p", "surface_revs:=0"], env=ros_env,
                             stderr=subprocess.PIPE, text=True)
    ctl = subprocess.Popen(["lqg_controller"], env=ros_env, stderr=subprocess.PIPE, text=True)
    ident = subprocess.Popen(["planer-identify", "--duration-s", "60"], env=ros_env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        status = ""
        while "mode: 1" not in status and time.monotonic() < deadline:      # the sweep is running
            status = subprocess.run(["planer-echo", "/spindle/controller_status", "--once"], env=ros_env,
                                    capture_output=True, text=True, timeout=60).stdout
        assert "mode: 1 (identifying)" in status, status
        sent = time.monotonic()
        ctl.send_signal(signal.SIGTERM)
        code = ctl.wait(timeout=10)
        took_s = time.monotonic() - sent
        answer, _ = ident.communicate(timeout=10)
    finally:
        for p in (plant, ctl, ident):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                p.wait(timeout=10)
    err = ctl.stderr.read()
    assert code == 0 and took_s < 1.0, f"exit {code} after {took_s:.2f} s: {err}"
    assert "Traceback" not in err and "[FATAL]" not in err, err
    assert "success: False" in answer and "shutting down" in answer, answer
    assert plant.returncode == 0


def test_a_controller_the_driver_does_not_obey_is_in_fault_not_tracking(ros_context, spin_nodes, wait_for):
    """Samples saying the driver obeys another commander: fault with the reason, 0 V; back to tracking (re-arm)
    once the driver obeys this controller again."""
    from planer_bringup.scenarios import appendix_b_model
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=_params(watchdog_clock="none",
                                                                            rearm_after_samples=20))
    ctl.controller.set_model(appendix_b_model())
    probe = Probe(ros_context)
    spin_nodes(ctl, probe)
    wait_for(lambda: probe.sample_pub.get_subscription_count() > 0, what="controller subscription")
    for k in range(10):
        probe.sample_pub.publish(_sample(k))
        time.sleep(1e-3)
    wait_for(lambda: _answered(probe, 9), what="the answer to sample 9")
    assert ctl.controller.status().mode is Mode.TRACKING
    for k in range(10, 40):
        s = _sample(k)
        s.commander = "/zero_controller"
        probe.sample_pub.publish(s)
        time.sleep(1e-3)
    wait_for(lambda: _answered(probe, 39), what="answers while another commands")
    status = ctl.controller.status()
    assert status.mode is Mode.FAULT and "not in charge: the driver obeys /zero_controller" in status.fault_reason
    assert all(c.voltage_b_v == 0.0 and c.voltage_d_v == 0.0 for c in probe.commands if 11 <= c.sample_index < 40)
    assert all(c.commander == "/lqg_controller" for c in probe.commands)
    for k in range(40, 70):
        s = _sample(k)
        s.commander = "/lqg_controller"
        probe.sample_pub.publish(s)
        time.sleep(1e-3)
    wait_for(lambda: _answered(probe, 69), what="answers once obeyed again")
    assert ctl.controller.status().mode is Mode.TRACKING and ctl.controller.status().rearms == 1
