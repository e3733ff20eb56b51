"""Near lights and flats at the nodes: dps_pipeline warns on /diagnostics when near lights have no flats and
refuses flats that do not belong; dps_camera refuses light positions it cannot render; the graph's set-up
takes flats of the simulated camera for the pipeline."""
import math

import pytest
from rclpy.parameter import Parameter

from planer_tools import diagnostics as diag
from vision_ps import flat_field as ff
from vision_ps.near_light import format_positions, positions_at_distance

pytestmark = pytest.mark.graph

NEAR = format_positions(positions_at_distance(300.0, 80.0, (0.0, 180.0, 150.0)))


def _pipeline(ctx, **params):
    from vision_ps.pipeline_node import DpsPipelineNode
    return DpsPipelineNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_near_lights_without_flats_warn_on_diagnostics_naming_the_cost(ros_context):
    node = _pipeline(ros_context, light_positions_mm=NEAR)
    try:
        level, message, values = node._judge(False)
        assert level == diag.WARN and "without flats" in message and "run-out" in message
        assert values["flats"] is False and values["light_positions_mm"] == NEAR
    finally:
        node.destroy_node()
    node = _pipeline(ros_context)
    try:
        level, message, _ = node._judge(False)
        assert "without flats" not in message
    finally:
        node.destroy_node()


def test_the_pipeline_refuses_flats_of_another_camera_at_start(ros_context, tmp_path):
    import numpy as np
    flat = ff.calibrate([np.full((128, 1292), 900 + k, np.uint16) for k in range(3)], 0, 1e-3, math.nan, NEAR)
    ff.save_flat(str(tmp_path / "f1.npz"), flat)
    ff.save_flat(str(tmp_path / "f2.npz"), flat)
    with pytest.raises(ValueError, match="parameter flat1 = .*1292 x 128 px; expected 1292 x 964 px"):
        _pipeline(ros_context, light_positions_mm=NEAR, flat1=str(tmp_path / "f1.npz"), flat2=str(tmp_path / "f2.npz"))


def test_the_camera_refuses_light_positions_it_cannot_render(ros_context):
    from vision_ps.camera_node import DpsCameraNode
    with pytest.raises(ValueError, match="parameter light_positions_mm.*zenith 60.0"):
        DpsCameraNode(context=ros_context, parameter_overrides=[
            Parameter("light_positions_mm", value=format_positions(positions_at_distance(300.0, 60.0, (0.0, 180.0)))),
            Parameter("height_px", value=64)])


def test_the_graph_takes_flats_of_its_simulated_camera_for_the_pipeline(tmp_path):
    from planer_bringup import machine_config as mc
    from planer_bringup.graph_specs import graph_nodes, near_lights
    lights = near_lights(300.0, 133.0, 0, str(tmp_path))
    pipe = lights["dps_pipeline"]
    rows = mc.node_parameters([mc.config_file(mc.CAMERA)], "dps_camera")["height_px"]
    for k in (0, 1):
        flat = ff.load_flat(pipe[f"flat{k + 1}"])
        assert flat.light_index == k and flat.shape == (rows, 1292) and flat.bits == 12
    specs = graph_nodes(1000.0, 133.0, [0.0] * 4, 0, corrector=True, lights=lights)
    cam = next(s for s in specs if s.executable == "dps_camera")
    ps = next(s for s in specs if s.executable == "dps_pipeline")
    assert cam.parameters["light_positions_mm"] == ps.parameters["light_positions_mm"] == pipe["light_positions_mm"]
    assert ps.parameters["flat1"] == pipe["flat1"]
    for spec in (cam, ps):
        assert not set(spec.parameters) & set(mc.node_parameters(spec.params_files, spec.executable))
    assert "flat1" not in near_lights(300.0, 133.0, 0, None)["dps_pipeline"]


@pytest.mark.parametrize("argv, words", [
    (["secondary-loop", "--graph", "--flats"], "--flats is for --light-distance-mm"),
    (["cutting", "--graph", "--light-distance-mm", "300"], "--light-distance-mm is for secondary-loop"),
    (["secondary-loop", "--graph", "--light-distance-mm", "50"], "expected 100..100000 mm"),
])
def test_planer_machine_refuses_lights_where_they_do_not_apply(argv, words, capsys):
    from planer_bringup.machine_cli import main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
