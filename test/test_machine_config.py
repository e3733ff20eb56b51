"""The machine's parameter files: what they hold, that every node reads them through --params-file, and
that the launch file starts the node list the graph runner starts."""
import importlib.util
import os
import subprocess
import sys
import types

import pytest

from planer_bringup import machine_config as mc
from planer_bringup.cut_machine import TABLE_8_6_CUTTERHEAD, TABLE_8_7_CUTTERHEAD
from planer_bringup.graph_specs import cutting_graph_nodes

pytestmark = pytest.mark.graph

SHARED = ("knife_positions_counts", "knife_radius_mm")


def _files(*names):
    return [mc.config_file(n) for n in names]


@pytest.mark.parametrize("name, head", [(mc.TABLE_8_7_MACHINE, TABLE_8_7_CUTTERHEAD),
                                        (mc.TABLE_8_6_TWO_KNIFE, TABLE_8_6_CUTTERHEAD)])
def test_the_cutterhead_files_hold_the_thesis_tables(name, head):
    plant = mc.node_parameters(_files(name), "spindle_plant")
    assert plant["knife_positions_counts"] == list(head.knife_counts)            # Tables 8.6 / 8.7
    assert plant["knife_radius_mm"] == head.radius_mm == 60.0                     # 120 mm diameter
    assert plant["knife_radii_mm"] == pytest.approx(head.radii_mm, abs=1e-12)    # 60 mm + the run-outs
    for node in ("dps_pipeline", "runout_reference", "runout_corrector", "lqg_controller"):
        got = mc.node_parameters(_files(name), node)
        assert {k: got[k] for k in SHARED} == {k: plant[k] for k in SHARED}      # one place: /**
        assert "knife_radii_mm" not in got
    assert "runouts_um" not in mc.node_parameters(_files(name), "runout_reference")   # a reading, per run


def test_files_are_read_as_rcl_does_later_files_and_node_sections_winning(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("/**:\n  ros__parameters:\n    x: 1\n    y: 1\n/n:\n  ros__parameters:\n    y: 2\n")
    b.write_text("n:\n  ros__parameters:\n    x: 3\n")
    assert mc.node_parameters([a, b], "n") == {"x": 3, "y": 2}
    assert mc.node_parameters([a, b], "other") == {"x": 1, "y": 1}


@pytest.mark.parametrize("text, words", [("n:\n  x: 1\n", "ros__parameters"),
                                         ("/ns/n:\n  ros__parameters:\n    x: 1\n", "without namespace")])
def test_a_file_in_another_form_is_refused_with_the_section(tmp_path, text, words):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ValueError, match=words):
        mc.node_parameters([bad], "n")
    with pytest.raises(ValueError, match="expected one of"):
        mc.config_file("tabel_8_7.yaml")


def test_the_files_are_installed_to_the_package_share():
    from ament_index_python.packages import get_package_share_directory
    share = get_package_share_directory("planer_bringup")
    for name in mc.CONFIG_FILES:
        assert os.path.isfile(os.path.join(share, "config", name)), name
    assert os.path.isfile(os.path.join(share, "launch", "machine.launch.py"))
    assert os.path.isfile(os.path.join(share, "launch", "sim.launch.py"))


def _node(ctx, factory, files, **params):
    import importlib

    from planer_bringup.graph_runner import NodeSpec
    module, cls = factory.split(":")
    spec = NodeSpec("pkg", "exe", factory, params, tuple(files))
    return getattr(importlib.import_module(module), cls)(context=ctx, cli_args=spec.ros_args())


NODES = {"spindle_plant": "plant_sim.spindle_plant_node:SpindlePlantNode",
         "runout_reference": "spindle_control.runout_reference_node:RunoutReferenceNode",
         "lqg_controller": "spindle_control.lqg_controller_node:LqgControllerNode",
         "dps_camera": "vision_ps.camera_node:DpsCameraNode",
         "dps_pipeline": "vision_ps.pipeline_node:DpsPipelineNode",
         "runout_corrector": "vision_ps.runout_corrector_node:RunoutCorrectorNode"}


@pytest.mark.parametrize("node", sorted(NODES))
def test_every_node_takes_its_machine_facts_from_the_params_files(node, ros_context):
    files = _files(mc.TABLE_8_6_TWO_KNIFE, mc.CAMERA)      # not the nodes' defaults (the Table 8.7 head)
    want = mc.node_parameters(files, node)
    run = {"spindle_plant": {"surface_revs": 0}, "runout_reference": {"runouts_um": [0.0, 70.0]}}.get(node, {})
    n = _node(ros_context, NODES[node], files, **run)
    try:
        declared = {k: v for k, v in want.items() if n.has_parameter(k)}
        assert "knife_positions_counts" in declared or node == "dps_camera"
        if node in ("dps_camera", "dps_pipeline"):
            assert {"height_px", "cutterhead_offset_mm"} <= set(declared)
        for k, v in declared.items():
            assert n.get_parameter(k).value == (pytest.approx(v) if isinstance(v, float) else v), k
    finally:
        n.destroy_node()


def test_a_run_setting_that_a_file_also_sets_is_refused():
    # rcl applies every --params-file over the -p assignments whatever their order, so the run's own
    # settings must not repeat a file's: the spec says which file already sets it
    from planer_bringup.graph_runner import GraphError, NodeSpec
    spec = NodeSpec("spindle_control", "runout_reference", NODES["runout_reference"],
                    {"knife_positions_counts": [0, 500, 1000, 1500]}, tuple(_files(mc.TABLE_8_7_MACHINE)))
    with pytest.raises(GraphError, match="knife_positions_counts.*table_8_7_machine.yaml"):
        spec.ros_args()


def test_every_spec_of_the_graphs_keeps_its_settings_apart_from_the_files():
    for kwargs in ({}, {"corrector": True}, {"controller": "zero"}):
        for spec in cutting_graph_nodes(**kwargs):
            given = mc.node_parameters(spec.params_files, spec.executable)
            assert not set(spec.parameters) & set(given), spec.executable
            assert spec.ros_args()[:2] == ["--ros-args", "--params-file"]


def test_fast_feeds_take_the_fast_camera_file_and_keep_their_settings_apart():
    from planer_bringup.graph_specs import FRAME_TRAVEL_MM, camera_file, graph_nodes
    from vision_ps.camera_setup import GUPPY_PRO_F125
    rows = mc.node_parameters(_files(mc.CAMERA), "dps_camera")["height_px"]
    edge = FRAME_TRAVEL_MM * GUPPY_PRO_F125.max_fps(rows)        # 974 mm/s at 256 rows
    assert camera_file(0.99 * edge) == mc.CAMERA and camera_file(1.01 * edge) == mc.CAMERA_FAST
    fast_rows = mc.node_parameters(_files(mc.CAMERA_FAST), "dps_camera")["height_px"]
    for feed in (133.0, 1000.0, 1670.0):
        specs = graph_nodes(5000.0, feed, [0.0, 0.0, 0.0, 0.0])
        cam = next(s for s in specs if s.executable == "dps_camera")
        given = mc.node_parameters(cam.params_files, "dps_camera")
        assert not set(cam.parameters) & set(given)
        # never above what the sensor reaches at the file's rows (the camera refuses that at configure)
        assert cam.parameters["fps"] <= GUPPY_PRO_F125.max_fps(given["height_px"])
        assert (given["height_px"] == fast_rows) == (feed >= 1000.0)


def test_lqg_controller_takes_the_knife_count_from_the_shared_positions(ros_context):
    n = _node(ros_context, NODES["lqg_controller"], _files(mc.TABLE_8_6_TWO_KNIFE))
    try:
        assert n.controller.config.knife_count == 2
    finally:
        n.destroy_node()


def test_a_node_process_started_with_params_file_reads_it(ros_env, tmp_path):
    from planer_bringup.graph_runner import find_executable
    over = tmp_path / "over.yaml"
    over.write_text("lqg_controller:\n  ros__parameters:\n    voltage_limit_v: 400.0\n")   # beyond 150 V
    exe = find_executable("spindle_control", "lqg_controller")
    out = subprocess.run([exe, "--ros-args", "--params-file", mc.config_file(mc.TABLE_8_7_MACHINE), "--params-file",
                          str(over)], env=ros_env, capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "voltage_limit_v" in lines[0], out.stderr


# ---------------------------------------------------------------------------------------- launch file
class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _fake_launch(monkeypatch, arguments):
    """``launch``/``launch_ros`` as far as the launch file uses them (they are not among the PyPI wheels):
    actions that record what they are given, LaunchConfiguration reading ``arguments``."""
    launch, actions, subs = (types.ModuleType(n) for n in ("launch", "launch.actions", "launch.substitutions"))
    launch_ros, ros_actions = types.ModuleType("launch_ros"), types.ModuleType("launch_ros.actions")
    launch.LaunchDescription = lambda entities: list(entities)
    actions.DeclareLaunchArgument = type("DeclareLaunchArgument", (_Recorded,), {})
    actions.OpaqueFunction = type("OpaqueFunction", (_Recorded,), {})

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]
    subs.LaunchConfiguration = LaunchConfiguration
    ros_actions.Node = type("Node", (_Recorded,), {})
    for name, module in {"launch": launch, "launch.actions": actions, "launch.substitutions": subs,
                         "launch_ros": launch_ros, "launch_ros.actions": ros_actions}.items():
        monkeypatch.setitem(sys.modules, name, module)
    from ament_index_python.packages import get_package_share_directory
    path = os.path.join(get_package_share_directory("planer_bringup"), "launch", "sim.launch.py")
    spec = importlib.util.spec_from_file_location("sim_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    entities = module.generate_launch_description()
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities
                if isinstance(e, actions.DeclareLaunchArgument)}
    opaque = [e for e in entities if isinstance(e, actions.OpaqueFunction)]
    assert len(opaque) == 1
    return declared, opaque[0].kwargs["function"]({**declared, **arguments})


@pytest.mark.parametrize("arguments, kwargs", [({}, {}), ({"rpm": "2000", "seed": "3", "corrector": "true"},
                                                        {"rpm": 2000.0, "seed": 3, "corrector": True})])
def test_the_sim_launch_file_starts_the_graph_runners_node_list(monkeypatch, arguments, kwargs):
    declared, nodes = _fake_launch(monkeypatch, arguments)
    assert declared == {"rpm": "1000.0", "seed": "0", "controller": "lqg", "corrector": "false"}
    specs = cutting_graph_nodes(**kwargs, processes=True)
    assert [(n.kwargs["package"], n.kwargs["executable"]) for n in nodes] == [(s.package, s.executable)
                                                                              for s in specs]
    for n, s in zip(nodes, specs):
        files, params = n.kwargs["parameters"][:-1], n.kwargs["parameters"][-1]
        assert files == list(s.params_files) and params == s.parameters     # the files, then the run's own
        assert all(os.path.isfile(f) for f in files)
    assert any(s.executable == "runout_corrector" for s in specs) == kwargs.get("corrector", False)
