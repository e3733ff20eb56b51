"""planer-lifecycle against a running lqg_controller started with autostart false: each call its own process
(``python -m planer_tools.lifecycle_cli``, as an operator runs it); bad arguments through its main, here."""
import contextlib
import io
import subprocess
import sys

import rclpy
from rclpy.parameter import Parameter

from planer_msgs.msg import ActuatorCommand
from planer_tools import contract
from planer_tools import lifecycle_cli
from plant_sim.spindle_plant_node import SpindlePlantNode
from spindle_control.lqg_controller_node import LqgControllerNode
import pytest

pytestmark = pytest.mark.graph


def _run(env, *argv):
    """planer-lifecycle in its own process: (exit code, stdout, stderr)."""
    done = subprocess.run([sys.executable, "-m", "planer_tools.lifecycle_cli", *argv], env=env, capture_output=True,
                          text=True, timeout=60)
    return done.returncode, done.stdout.strip(), done.stderr.strip()


def _cli(*argv):
    """planer-lifecycle's main in this process (arguments only: it fails before rclpy starts)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = lifecycle_cli.main(list(argv))
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue().strip(), err.getvalue().strip()


def _graph(ros_context, spin_nodes, wait_for, namespace, **ctl_params):
    """Plant and controller under their own namespace per test: a discovering process can lose a managed
    node's services to an earlier node of the same name in this test process."""
    plant = SpindlePlantNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter("rpm", value=1000.0), Parameter("surface_revs", value=0), Parameter("lockstep_timeout_s", value=1.0),
        Parameter("lockstep_max_speed", value=1.0)])    # real time: the calls' processes get the CPU they need
    ctl = LqgControllerNode(context=ros_context, namespace=namespace, parameter_overrides=[
        Parameter(k, value=v) for k, v in ({"rpm": 1000.0, "watchdog_clock": "none", "autostart": False}
                                              | ctl_params).items()])
    commands = []
    watcher = rclpy.create_node("lifecycle_cli_watcher", context=ros_context, namespace=namespace)
    watcher.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, commands.append, contract.CONTROL_STREAM)
    spin_nodes(plant, ctl, watcher)
    wait_for(lambda: plant.samples_published > 100, what="samples flowing")
    return plant, ctl, commands


def _more_samples(plant, wait_for, n: int):
    start = plant.samples_published
    wait_for(lambda: plant.samples_published >= start + n, timeout_s=60, what=f"{n} more samples")


def _zero(commands) -> bool:
    return bool(commands) and all(c.voltage_b_v == 0.0 and c.voltage_d_v == 0.0 for c in commands)


def test_planer_lifecycle_gets_and_changes_the_state_and_names_refusals(ros_context, spin_nodes, wait_for, ros_env):
    plant, ctl, commands = _graph(ros_context, spin_nodes, wait_for, "/cli")
    assert _run(ros_env, "cli/lqg_controller", "get") == (0, "unconfigured", "")

    code, out, err = _run(ros_env, "cli/lqg_controller", "activate")
    assert code == 1 and out == "unconfigured" and len(err.splitlines()) == 1
    assert "refused activate: activate is not a transition from unconfigured" in err and "configure" in err

    for verb, after in (("configure", "inactive"), ("activate", "active"), ("deactivate", "inactive"),
                        ("cleanup", "unconfigured")):
        assert _run(ros_env, "/cli/lqg_controller", verb) == (0, after, ""), verb
    assert _zero(commands) and plant.missed == 0      # never identified: 0 V throughout

    for bad in (["lqg_controller", "start"], ["lqg_controller"], ["lqg_controller", "get", "--timeout-s", "nan"],
                ["lqg controller", "get"]):
        code, out, err = _cli(*bad)
        assert code == 2 and out == "" and err.startswith("planer-lifecycle:") and len(err.splitlines()) == 1, bad
    code, out, err = _run(ros_env, "no_such_node", "get", "--timeout-s", "1")
    assert code == 2 and "no lifecycle service /no_such_node/get_state" in err


def test_a_configure_refused_by_the_node_gives_its_reason(ros_context, spin_nodes, wait_for, ros_env):
    plant, ctl, commands = _graph(ros_context, spin_nodes, wait_for, "/cli_refusal", watchdog_clock="sometimes")
    code, out, err = _run(ros_env, "cli_refusal/lqg_controller", "configure")
    assert code == 1 and out == "unconfigured", (out, err)
    assert "refused configure" in err and "watchdog_clock" in err, err
    _more_samples(plant, wait_for, 100)
    assert _zero(commands)
