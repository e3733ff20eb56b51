"""A second spindle_plant started by mistake on the domain of a running graph: every consumer of
/spindle/sample and /feed/sample reports it at ERROR naming both publishers and keeps to the stream it
took first; none crashes (dps_pipeline used to die with an IndexError in encoder_log)."""
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
from vision_ps.camera_node import DpsCameraNode
from vision_ps.pipeline_node import DpsPipelineNode
from vision_ps.runout_corrector_node import RunoutCorrectorNode

pytestmark = pytest.mark.graph


def _params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def test_a_second_driver_is_refused_and_reported_by_every_consumer(ros_context, spin_nodes, wait_for):
    first = SpindlePlantNode(context=ros_context, parameter_overrides=_params(surface_revs=0))
    ctl = LqgControllerNode(context=ros_context, parameter_overrides=_params(watchdog_clock="none"))
    pipeline = DpsPipelineNode(context=ros_context)
    corrector = RunoutCorrectorNode(context=ros_context)
    camera = DpsCameraNode(context=ros_context)
    watcher = Node("watcher", context=ros_context)
    diagnostics = []
    watcher.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, diagnostics.append, 100)
    spin_nodes(first, ctl, pipeline, corrector, camera, watcher)
    wait_for(lambda: first.samples_published > 2000, timeout_s=60, what="2 s of the first driver")
    second = SpindlePlantNode(context=ros_context, parameter_overrides=_params(surface_revs=0, seed=5))
    spin_nodes(second)
    wait_for(lambda: second.samples_published > 30, timeout_s=30, what="the second driver publishing")
    wait_for(lambda: ctl._samples_from.source.refused > 10, timeout_s=10, what="the controller refusing")
    start = first.samples_published
    wait_for(lambda: first.samples_published > start + 1000, timeout_s=60, what="1 s more of the first driver")
    assert first.missed == 0                         # the controller kept answering the first driver, in time
    src = ctl._samples_from.source
    assert src.handovers == 0 and abs(src.index - first.sample_index) <= 2
    assert len(src.publishers) == 2 and all("/spindle_plant" in p for p in src.publishers)
    for s in [*pipeline._sources, *corrector._sources, camera._feed_from]:
        wait_for(lambda s=s: len(s.source.publishers) == 2, timeout_s=5,
                 what=f"{s.node.get_name()} naming both ({s.topic})")
        assert s.source.refused > 0 and s.source.handovers == 0, (s.topic, vars(s.source))
    wait_for(lambda: any(s.level == s.ERROR and s.name.startswith("lqg_controller") and "2 publishers on "
                         "/spindle/sample" in s.message for d in diagnostics for s in d.status),
             timeout_s=5, what="the controller's ERROR on /diagnostics")
    wait_for(lambda: any(s.level == s.ERROR and s.name.startswith("dps_pipeline") and "2 publishers on"
                         in s.message for d in diagnostics for s in d.status),
             timeout_s=5, what="dps_pipeline's ERROR on /diagnostics")
