"""launch/machine.launch.py: parsed against stand-ins of launch/launch_ros that record what it asks for (neither is
among the PyPI wheels; tools/check-ros2-cli.sh runs it with the real ``ros2 launch``), and its node list
(planer_bringup.machine_launch) checked as plain data."""
import importlib.util
import os
import re
import sys
import types

import pytest
from lifecycle_msgs.msg import Transition

from planer_bringup import machine_launch as ml

pytestmark = pytest.mark.unit


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _load(monkeypatch):
    """The launch file with recording stand-ins; returns (module, the stand-in classes by name)."""
    names = {"launch": ["LaunchDescription"],
             "launch.actions": ["DeclareLaunchArgument", "EmitEvent", "GroupAction", "OpaqueFunction",
                                "RegisterEventHandler"],
             "launch.events": [], "launch.substitutions": [], "launch_ros": [],
             "launch_ros.actions": ["LifecycleNode", "Node", "PushRosNamespace"],
             "launch_ros.event_handlers": ["OnStateTransition"], "launch_ros.events": [],
             "launch_ros.events.lifecycle": ["ChangeState"]}
    made = {}
    for module_name, classes in names.items():
        module = types.ModuleType(module_name)
        for cls in classes:
            made[cls] = type(cls, (_Recorded,), {})
            setattr(module, cls, made[cls])
        monkeypatch.setitem(sys.modules, module_name, module)
    sys.modules["launch"].LaunchDescription = lambda entities: list(entities)
    sys.modules["launch.events"].matches_action = lambda action: ("matches", action)

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]
    sys.modules["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    from ament_index_python.packages import get_package_share_directory
    path = os.path.join(get_package_share_directory("planer_bringup"), "launch", "machine.launch.py")
    spec = importlib.util.spec_from_file_location("machine_launch_file", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, made


def _launch(monkeypatch, **arguments):
    module, made = _load(monkeypatch)
    entities = module.generate_launch_description()
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities if isinstance(e, made["DeclareLaunchArgument"])}
    (opaque,) = [e for e in entities if isinstance(e, made["OpaqueFunction"])]
    return declared, opaque.kwargs["function"]({**declared, **arguments}), made


def test_the_launch_file_declares_driver_namespace_sim_time_and_the_parameter_files(monkeypatch):
    declared, _, _ = _launch(monkeypatch)
    assert set(declared) == {"driver", "namespace", "use_sim_time", "params_file", "camera_params_file",
                             "extra_params_file", "vision"}
    assert declared["driver"] == "sim" and declared["namespace"] == "" and declared["use_sim_time"] == "false"
    assert os.path.isfile(declared["params_file"]) and declared["params_file"].endswith("table_8_7_machine.yaml")
    assert os.path.isfile(declared["camera_params_file"]) and declared["extra_params_file"] == ""
    from ament_index_python.packages import get_package_share_directory
    text = open(os.path.join(get_package_share_directory("planer_bringup"), "launch", "machine.launch.py")).read()
    assert "machine_graph" not in text and "dial_gauge" not in text          # nothing from the experiments


def test_a_namespaced_sim_machine_brings_the_managed_nodes_up_through_lifecycle_events(monkeypatch):
    _, out, made = _launch(monkeypatch, namespace="/top")
    (group,) = out
    assert isinstance(group, made["GroupAction"])
    push, *entities = group.args[0]
    assert isinstance(push, made["PushRosNamespace"]) and push.args == ("/top",)
    nodes = [e for e in entities if isinstance(e, (made["LifecycleNode"], made["Node"]))]
    assert [n.kwargs["executable"] for n in nodes] == ["spindle_plant", "runout_reference", "lqg_controller",
                                                       "dps_camera", "dps_pipeline", "defect_classifier"]
    for node in nodes:
        managed = isinstance(node, made["LifecycleNode"])
        assert managed == (node.kwargs["executable"] in ml.MANAGED)
        values = node.kwargs["parameters"][-1]
        assert values.get("autostart") is (False if managed else None)
        assert values["use_sim_time"] is False
        if not managed:
            continue
        assert node.kwargs["namespace"] == ""            # the group's namespace applies
        i = entities.index(node)
        handler, configure = entities[i - 1], entities[i + 1]
        on = handler.args[0]
        assert isinstance(on, made["OnStateTransition"]) and on.kwargs["target_lifecycle_node"] is node
        assert (on.kwargs["start_state"], on.kwargs["goal_state"]) == ("configuring", "inactive")
        (activate,) = on.kwargs["entities"]
        assert activate.kwargs["event"].kwargs == {"lifecycle_node_matcher": ("matches", node),
                                                   "transition_id": Transition.TRANSITION_ACTIVATE}
        assert configure.kwargs["event"].kwargs == {"lifecycle_node_matcher": ("matches", node),
                                                    "transition_id": Transition.TRANSITION_CONFIGURE}


def test_machine_nodes_external_driver_sim_time_and_files():
    nodes = ml.machine_nodes("external", "/bottom", "true", ["/a.yaml", "", "/b.yaml"], vision="false")
    assert [n.executable for n in nodes] == ["runout_reference", "lqg_controller"]      # no driver node
    for n in nodes:
        assert n.parameters[:2] == ["/a.yaml", "/b.yaml"] and n.parameters[2]["use_sim_time"] is True
    ctl = nodes[1].parameters[2]
    assert "watchdog_clock" not in ctl       # the default 'plant': on unless the driver says lock-step
    sim = ml.machine_nodes("sim", use_sim_time="true")
    assert sim[0].executable == "spindle_plant" and sim[0].parameters[-1]["use_sim_time"] is False   # the clock


@pytest.mark.parametrize("kwargs, message", [
    ({"driver": "ethercat"}, "driver:='ethercat': no driver node of this project takes a hardware interface"),
    ({"namespace": "top"}, "namespace:='top': expected '' or an absolute namespace"),
    ({"namespace": "/top/"}, "namespace:='/top/'"),
    ({"use_sim_time": "yes"}, "use_sim_time:='yes': expected true or false"),
    ({"vision": "1"}, "vision:='1': expected true or false"),
])
def test_bad_launch_arguments_are_refused_with_what_to_use(kwargs, message):
    with pytest.raises(ml.LaunchError, match=re.escape(message)):
        ml.machine_nodes(**kwargs)
