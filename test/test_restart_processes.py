"""A controller process killed mid-pass and restarted: the plant goes safe, the new controller reloads its
gains from the knowledge base, recovers the latched run-out reference and re-acquires the index."""
import signal
import subprocess
import time

from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand, ControllerStatus, SpindleSample
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.knowledge_base import KnowledgeBase, KnowledgeBaseEntry
from spindle_control.runout_reference_node import RunoutReferenceNode
from planer_bringup.scenarios import identify_on_machine
import pytest

pytestmark = pytest.mark.graph


def test_killed_controller_restarts_into_tracking(ros_context, spin_nodes, wait_for, ros_env, tmp_path):
    """Slow (a graph of processes, a controller killed and restarted, identification reloaded, about 25 s)."""
    ident = identify_on_machine("rig", seed=0)
    kb_path = tmp_path / "gains.yaml"
    kb = KnowledgeBase()
    kb.store(KnowledgeBaseEntry(cutterhead_mass_g=190.0, rpm=1000.0, model=ident.model, alpha=0.01, rho=100.0,
                                inter_sample=ident.inter_sample, model_order=ident.order))
    kb.save(kb_path)
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("rpm", value=1000.0), Parameter("surface_revs", value=0),
        Parameter("lockstep_timeout_s", value=0.02)])
    watcher = Node("status_watcher", context=ros_context)
    statuses, commands, counts = [], [], {}
    watcher.create_subscription(ControllerStatus, contract.CONTROLLER_STATUS, statuses.append, contract.RESULTS)
    watcher.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, commands.append, contract.CONTROL_STREAM)
    watcher.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE,
                                lambda s: counts.__setitem__(s.sample_index, (s.encoder_count, s.index_seen)),
                                contract.CONTROL_STREAM)
    reference = RunoutReferenceNode(context=ros_context)
    spin_nodes(plant, watcher, reference)
    args = ["lqg_controller", "--ros-args", "-p", f"knowledge_base_path:={kb_path}", "-p", "rpm:=1000.0",
            "-p", "watchdog_clock:=none"]

    def tracking_with_reference():
        return statuses and statuses[-1].mode == ControllerStatus.MODE_TRACKING and statuses[-1].reference_revision == 1

    logs = [open(tmp_path / f"controller_{i}.log", "w") for i in (1, 2)]   # files: a full pipe would block it
    first = subprocess.Popen(args, env=ros_env, stderr=logs[0], text=True)
    second = None
    try:
        wait_for(tracking_with_reference, timeout_s=60, what="first controller tracking the reference")
        first.send_signal(signal.SIGKILL)          # killed mid-pass, no clean shutdown
        first.wait(timeout=10)
        missed_at_kill = plant.missed
        # the plant first applies the dead controller's horizon (300 periods, each after a 0.02 s lock-step
        # timeout), then holds and falls to 0 V: a safe stop some 6 s of plant waiting later
        wait_for(lambda: plant.safe_stops >= 1, timeout_s=60, what="plant safe stop")
        assert plant.machine.last_reading.applied_voltage_d_v == 0.0
        statuses.clear()
        commands.clear()
        started_at = plant.machine.last_reading.sample_index
        second = subprocess.Popen(args, env=ros_env, stderr=logs[1], text=True)
        try:
            wait_for(tracking_with_reference, timeout_s=60, what="restarted controller tracking the reference")
        except BaseException:
            print(f"last statuses: {statuses[-3:]}\nrestarted controller's log:\n"
                  f"{(tmp_path / 'controller_2.log').read_text()[-3000:]}")
            raise
        missed_after_restart = plant.missed
        first_idx = plant.machine.last_reading.sample_index
        time.sleep(1.0)
        last_idx = plant.machine.last_reading.sample_index
        answered = {c.sample_index for c in commands if first_idx < c.sample_index <= last_idx}
        print(f"restart: {len(answered)} of {last_idx - first_idx} samples answered in the second after tracking, "
              f"{plant.missed - missed_after_restart} of them late (> 20 ms)")
        # the loop is closed again: the controller answers the samples (whether within the 20 ms lock-step
        # timeout depends on the machine's load, so that is printed, not asserted)
        assert last_idx - first_idx >= 40 and len(answered) >= 0.9 * (last_idx - first_idx)
        assert plant.missed > missed_at_kill             # the outage was counted
        assert statuses[-1].model_revision >= 1           # gains from the knowledge base, no re-identification
        # The reference came from the latched topic: published once, long before this process existed.
        assert reference.revision == 1 and statuses[-1].reference_revision == 1
        # The restarted controller joined a stream whose encoder had its index long ago (index_seen true
        # from its first sample); it acquires the index itself at the first wrap it sees. Samples that
        # queued up while it started are caught up (estimator only, not answered), so that wrap may lie
        # before its first answer: a wrap after it was started, no later than the first after that answer.
        k0 = commands[0].sample_index
        assert counts[k0][1]                              # the driver's index_seen was already true
        wraps = [k for k in sorted(counts) if k > started_at and counts[k][1]
                 and counts.get(k - 1, (0, False))[1] and counts[k][0] < counts[k - 1][0]]
        first_after = next(k for k in wraps if k > k0)
        acquired = {st.index_acquired_sample for st in statuses if st.index_acquired_sample >= 0}
        assert len(acquired) == 1, acquired
        cross = next(iter(acquired))
        assert cross in wraps and cross <= first_after, (cross, wraps[:4], k0)
        # the reference is in use only once the index is acquired ...
        assert all(st.index_acquired_sample >= 0 for st in statuses if st.reference_revision != 0)
        # ... and no run-out pulse (~80 V here: 12 um / 1.26 / 0.12 um/V) is commanded before it, only
        # vibration regulation (a few V); the pulses come at the first revolution boundary after both the
        # crossing and the latched reference's arrival (discovery may take longer than a lock-step revolution)
        volts = {c.sample_index: c.voltage_d_v for c in commands}
        before = [abs(v) for k, v in volts.items() if k < cross]
        pulses = [k for k, v in sorted(volts.items()) if abs(v) > 40.0]
        print(f"restart: first sample {k0}, index crossing {cross}, |V| before max {max(before, default=0.0):.2f}, "
              f"first pulse at {pulses[0] if pulses else None}")
        assert max(before, default=0.0) < 10.0      # none answered before it when it was caught up
        assert pulses and pulses[0] >= cross
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)
        for log in logs:
            log.close()
