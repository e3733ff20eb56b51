"""A parameter a node cannot change at run time is refused, never accepted and ignored (issue 18).

Each node is started in-process and its parameters are set through its parameter service, as
``ros2 param set`` / ``planer-param set`` does: a parameter the node reads only at start is refused
with rclpy's "read-only" reason and keeps its value; a live one (re-read by an on-set callback) is
applied at once.  Every declared parameter is one or the other.  (zero_controller declares none;
lqg_controller has its own tests in test_faults.py.)
"""
import subprocess

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from planer_msgs.msg import RunoutReference
from planer_tools import contract

pytestmark = pytest.mark.graph

BUILT_IN = {"use_sim_time", "start_type_description_service"}   # rclpy's own, not the node's


def _spindle_plant(ctx, tmp_path):
    from plant_sim.spindle_plant_node import SpindlePlantNode
    return SpindlePlantNode(context=ctx, parameter_overrides=[Parameter("surface_revs", value=0)])


def _replay(ctx, tmp_path):
    from plant_sim.replay import write_log
    from plant_sim.replay_node import ReplayNode
    from plant_sim.machine import SimulatedSpindle, SpindleConfig
    machine = SimulatedSpindle(SpindleConfig(), seed=3)
    log = tmp_path / "log.csv"
    write_log(log, [machine.last_reading] + [machine.step(0.0, 0.0) for _ in range(20)])
    return ReplayNode(context=ctx, parameter_overrides=[Parameter("log_path", value=str(log)),
                                                        Parameter("wait_for_subscribers", value=1)])


def _runout_reference(ctx, tmp_path):
    from spindle_control.runout_reference_node import RunoutReferenceNode
    return RunoutReferenceNode(context=ctx)


def _dps_camera(ctx, tmp_path):
    from vision_ps.camera_node import DpsCameraNode
    return DpsCameraNode(context=ctx, parameter_overrides=[Parameter("height_px", value=64)])


def _dps_pipeline(ctx, tmp_path):
    from vision_ps.pipeline_node import DpsPipelineNode
    return DpsPipelineNode(context=ctx)


def _runout_corrector(ctx, tmp_path):
    from vision_ps.runout_corrector_node import RunoutCorrectorNode
    return RunoutCorrectorNode(context=ctx)


def _defect_classifier(ctx, tmp_path):
    from defect_analysis.classifier_node import DefectClassifierNode
    return DefectClassifierNode(context=ctx)


REFERENCE_FIELDS = {"runouts_um", "knife_positions_counts", "reference_knife", "pulse_shape",
                    "pulse_width_fraction", "rise_time_s", "fall_time_s"}

# node name: (make it, a read-only parameter, a value of its type, the live parameters)
NODES = {
    "spindle_plant": (_spindle_plant, "rpm", 2000.0, set()),
    "replay": (_replay, "rate_factor", 2.0, set()),
    "runout_reference": (_runout_reference, "first_revision", 5, REFERENCE_FIELDS),
    "dps_camera": (_dps_camera, "exposure_s", 2e-3, set()),
    "dps_pipeline": (_dps_pipeline, "k1", -0.2, set()),
    "runout_corrector": (_runout_corrector, "gain", 0.5, set()),
    "defect_classifier": (_defect_classifier, "cutoff_mm", 0.2, set()),
}


def _set_remotely(client_node, node_name, wait_for, **values):
    """Like `ros2 param set`: through the node's parameter service."""
    client = AsyncParameterClient(client_node, node_name)
    wait_for(lambda: client.services_are_ready(), timeout_s=10, what=f"{node_name} parameter services")
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    wait_for(future.done, timeout_s=10, what=f"set_parameters {values}")
    return future.result().results


@pytest.mark.parametrize("node_name", sorted(NODES))
def test_a_start_only_parameter_set_at_run_time_is_refused_as_read_only(node_name, ros_context, spin_nodes,
                                                                         wait_for, tmp_path):
    make, name, value, live = NODES[node_name]
    node = make(ros_context, tmp_path)
    assert node.get_name() == node_name
    declared = set(node._parameters) - BUILT_IN
    assert live <= declared
    assert {n for n in declared if not node.describe_parameter(n).read_only} == live
    before = node.get_parameter(name).value
    client = Node("param_client", context=ros_context)
    spin_nodes(node, client)
    result = _set_remotely(client, node_name, wait_for, **{name: value})[0]
    assert not result.successful and "read-only" in result.reason and name in result.reason, result.reason
    assert node.get_parameter(name).value == before


def test_runout_reference_applies_a_live_change_at_once(ros_context, spin_nodes, wait_for, tmp_path):
    node = _runout_reference(ros_context, tmp_path)
    client = Node("param_client", context=ros_context)
    got = []
    client.create_subscription(RunoutReference, contract.RUNOUT_REFERENCE, got.append, contract.LATCHED)
    spin_nodes(node, client)
    wait_for(lambda: got, timeout_s=10, what="the first reference")
    assert got[-1].revision == 1
    result = _set_remotely(client, "runout_reference", wait_for, runouts_um=[0.0, -10.0, -3.0, 2.0])[0]
    assert result.successful, result.reason
    wait_for(lambda: got[-1].revision == 2, timeout_s=10, what="the new revision")
    assert list(got[-1].runout_um) == [0.0, -10.0, -3.0, 2.0]
    assert list(node.get_parameter("runouts_um").value) == [0.0, -10.0, -3.0, 2.0]


def test_planer_param_set_of_the_pipelines_k1_is_refused_as_read_only(ros_context, spin_nodes, ros_env, tmp_path):
    node = _dps_pipeline(ros_context, tmp_path)
    spin_nodes(node)
    out = subprocess.run(["planer-param", "set", "dps_pipeline", "k1", "-0.2"], env=ros_env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert out.stderr.startswith("planer-param: refused") and "read-only" in out.stderr and "k1" in out.stderr, \
        out.stderr
    assert node.get_parameter("k1").value == -0.11749
