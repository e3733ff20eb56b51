"""One planing machine (or one head of several) on a ROS install: the driver, the controller and the vision chain.

    ros2 launch planer_bringup machine.launch.py [driver:=sim|external] [namespace:=/top] [use_sim_time:=false]
        [params_file:=<machine.yaml>] [camera_params_file:=<camera.yaml>] [extra_params_file:=<yours.yaml>]
        [vision:=true]

``driver:=sim``: the simulated machine (spindle_plant) as the driver; ``external``: no driver node, the rig's
driver runs elsewhere and publishes the contract's topics; any other value (a hardware interface) is refused:
no driver node of this project takes one yet.  ``namespace:=/top`` puts every node, topic, service and action
under /top (PushRosNamespace), so several heads share a domain.  The node list and the parameters are
``planer_bringup.machine_launch.machine_nodes``; the managed nodes (driver, controller, camera) start unconfigured
and are configured, then activated, through launch_ros lifecycle events.  The controller is not identified at
start: send the Identify action (``ros2 action send_goal <ns>/spindle/identify planer_msgs/action/Identify {}``,
or ``planer-identify --namespace <ns>``).  The simulated experiment with its dial gauge is ``sim.launch.py``.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, GroupAction, OpaqueFunction, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node, PushRosNamespace
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition


def _config(name: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    return os.path.join(get_package_share_directory("planer_bringup"), "config", name)


ARGUMENTS = (("driver", "sim", "sim (spindle_plant), external (the rig's driver runs elsewhere)"),
             ("namespace", "", "namespace of every node, e.g. /top ('' = none)"),
             ("use_sim_time", "false", "nodes follow /clock (the simulated driver publishes it)"),
             ("params_file", _config("table_8_7_machine.yaml"), "the machine's parameter file"),
             ("camera_params_file", _config("camera.yaml"), "the camera's parameter file ('' = none)"),
             ("extra_params_file", "", "your own parameter file, applied last ('' = none)"),
             ("vision", "true", "start dps_camera, dps_pipeline and defect_classifier"))


def _lifecycle(node) -> list:
    """configure now, activate once it is inactive after configuring (not after a later deactivate)."""
    def change(transition):
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=transition))
    return [RegisterEventHandler(OnStateTransition(target_lifecycle_node=node, start_state="configuring",
                                                   goal_state="inactive",
                                                   entities=[change(Transition.TRANSITION_ACTIVATE)])),
            node, change(Transition.TRANSITION_CONFIGURE)]


def _machine(context):
    from planer_bringup.machine_launch import machine_nodes
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    files = [arg["params_file"], arg["camera_params_file"], arg["extra_params_file"]]
    entities = []
    for spec in machine_nodes(arg["driver"], arg["namespace"], arg["use_sim_time"], files, arg["vision"]):
        common = dict(package=spec.package, executable=spec.executable, name=spec.executable, output="screen",
                      parameters=spec.parameters)
        if spec.managed:
            entities += _lifecycle(LifecycleNode(namespace="", **common))
        else:
            entities.append(Node(**common))
    ns = arg["namespace"]
    return [GroupAction([PushRosNamespace(ns), *entities])] if ns not in ("", "/") else entities


def generate_launch_description():
    return LaunchDescription([*(DeclareLaunchArgument(name, default_value=default, description=text)
                                for name, default, text in ARGUMENTS),
                              OpaqueFunction(function=_machine)])
