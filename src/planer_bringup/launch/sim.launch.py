"""The simulated cutting experiment on a ROS install, one process per node, with the parameter files.

    ros2 launch planer_bringup sim.launch.py [rpm:=1000] [seed:=0] [controller:=lqg|zero] [corrector:=false]

(``machine.launch.py`` launches a machine against a real or simulated driver; this file is the experiment.)

The node list is ``planer_bringup.graph_specs.cutting_graph_nodes``: the one ``planer-machine cutting
--processes`` and the tests start, so this file cannot drift from them.  Each node gets the same
``--params-file`` files (``share/planer_bringup/config``: the Table 8.7 cutterhead and the camera) and then
the run's own parameters (speed, feed, seed, the dial gauge's run-outs), as ``ros2 run`` would.  The
controller is not identified at start: call Identify (``planer-identify``) as the cutting scenario does.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = (("rpm", "1000.0", "spindle speed [rpm]; the feed gives a 2 mm pitch"),
             ("seed", "0", "simulation seed (plant, camera, dial gauge)"),
             ("controller", "lqg", "'lqg' (runout_reference + lqg_controller) or 'zero' (0 V)"),
             ("corrector", "false", "add runout_corrector (the secondary loop)"))


def _nodes(context):
    from planer_bringup.graph_specs import cutting_graph_nodes
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    specs = cutting_graph_nodes(float(arg["rpm"]), int(arg["seed"]), processes=True,
                                corrector=arg["corrector"].lower() in ("true", "1", "yes"),
                                controller=arg["controller"])
    return [Node(package=s.package, executable=s.executable, output="screen",
                 parameters=[*s.params_files, dict(s.parameters)]) for s in specs]


def generate_launch_description():
    return LaunchDescription([*(DeclareLaunchArgument(name, default_value=default, description=text)
                                for name, default, text in ARGUMENTS),
                              OpaqueFunction(function=_nodes)])
