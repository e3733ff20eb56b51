"""A controller process killed mid-pass and restarted: the plant goes safe, the new controller reloads its
gains from the knowledge base, recovers the latched run-out reference and re-acquires the index."""
import signal
import subprocess
import time

from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import ControllerStatus
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.knowledge_base import KnowledgeBase, KnowledgeBaseEntry
from spindle_control.runout_reference_node import RunoutReferenceNode
from spindle_control.scenarios import identify_on_machine


def test_killed_controller_restarts_into_tracking(ros_context, spin_nodes, wait_for, ros_env, tmp_path):
    ident = identify_on_machine("rig", seed=0)
    kb_path = tmp_path / "gains.yaml"
    kb = KnowledgeBase()
    kb.store(KnowledgeBaseEntry(cutterhead_mass_g=190.0, rpm=1000.0, model=ident.model, alpha=0.01, rho=100.0,
                                inter_sample=ident.inter_sample, model_order=ident.order))
    kb.save(kb_path)
    plant = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("rpm", value=1000.0), Parameter("surface_revs", value=0), Parameter("lockstep_timeout_s", value=0.02)])
    watcher = Node("status_watcher", context=ros_context)
    statuses = []
    watcher.create_subscription(ControllerStatus, contract.CONTROLLER_STATUS, statuses.append, contract.RESULTS)
    spin_nodes(plant, watcher, RunoutReferenceNode(context=ros_context))
    args = ["lqg_controller", "--ros-args", "-p", f"knowledge_base_path:={kb_path}", "-p", "rpm:=1000.0",
            "-p", "watchdog_clock:=none"]

    def tracking_with_reference():
        return statuses and statuses[-1].mode == ControllerStatus.MODE_TRACKING and statuses[-1].reference_revision == 1

    first = subprocess.Popen(args, env=ros_env, stderr=subprocess.PIPE, text=True)
    second = None
    try:
        wait_for(tracking_with_reference, timeout_s=60, what="first controller tracking the reference")
        first.send_signal(signal.SIGKILL)          # killed mid-pass, no clean shutdown
        first.wait(timeout=10)
        missed_at_kill = plant.missed
        wait_for(lambda: plant.safe_stops >= 1, timeout_s=10, what="plant safe stop")
        assert plant.machine.last_reading.applied_voltage_d_v == 0.0
        statuses.clear()
        second = subprocess.Popen(args, env=ros_env, stderr=subprocess.PIPE, text=True)
        wait_for(tracking_with_reference, timeout_s=60, what="restarted controller tracking the reference")
        missed_after_restart = plant.missed
        time.sleep(1.0)
        assert plant.missed - missed_after_restart <= 2   # the loop is closed again
        assert plant.missed > missed_at_kill             # the outage was counted
        assert statuses[-1].model_revision >= 1           # gains from the knowledge base, no re-identification
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)
