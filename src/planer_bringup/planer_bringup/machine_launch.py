"""What ``launch/machine.launch.py`` starts, as plain data (no launch import, so the suite checks it).

``machine_nodes(driver, ...)``: one ``LaunchedNode`` per node of one machine (or one head, under ``namespace``):
the driver, ``runout_reference``, ``lqg_controller`` and, with ``vision``, ``dps_camera``, ``dps_pipeline`` and
``defect_classifier``.  ``driver``: ``sim`` (``spindle_plant``, the simulated machine, paced at real time so a
camera keeps up), ``external`` (no driver node: the rig's driver runs elsewhere and publishes the contract's
topics), or a hardware interface name, which a driver node would take as a parameter; no driver node of this
project takes one yet, so that is refused (``LaunchError``) with what to use instead.  Every node gets the
parameter files in order, then ``use_sim_time`` (the simulated driver, the clock's source, never).  The
controller keeps its default ``watchdog_clock`` ``plant``: the wall-clock watchdog is on unless the driver says
``mode: lockstep``.  The managed nodes (``MANAGED``) start with ``autostart: false`` and are brought up by the
launch file's lifecycle events (configure, then activate).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

__all__ = ["DRIVERS", "LaunchError", "LaunchedNode", "MANAGED", "machine_nodes", "namespace_problem"]

DRIVERS = ("sim", "external")
MANAGED = ("spindle_plant", "lqg_controller", "dps_camera")
SIM_SPEED = 1.0                # the simulated driver at most real time (lock-step), as a camera needs
_NS = re.compile(r"(/[A-Za-z][A-Za-z0-9_]*)+\Z")


class LaunchError(ValueError):
    """A launch argument that cannot be honoured (one line: what, the value, what is expected)."""


@dataclass(frozen=True)
class LaunchedNode:
    package: str
    executable: str
    parameters: list = field(default_factory=list)   # parameter files (paths), then one dict of values
    managed: bool = False


def namespace_problem(namespace: str) -> str | None:
    if namespace in ("", "/") or _NS.match(namespace):
        return None
    return f"namespace:={namespace!r}: expected '' or an absolute namespace such as /top (letters, digits, _)"


def _truth(name: str, text: str) -> bool:
    value = str(text).strip().lower()
    if value not in ("true", "false"):
        raise LaunchError(f"{name}:={text!r}: expected true or false")
    return value == "true"


def machine_nodes(driver: str = "sim", namespace: str = "", use_sim_time: str = "false", params_files=(),
                  vision: str = "true") -> list:
    """The nodes of one machine (see the module's docstring); LaunchError on a bad argument."""
    if problem := namespace_problem(namespace):
        raise LaunchError(problem)
    sim_time, with_vision = _truth("use_sim_time", use_sim_time), _truth("vision", vision)
    if driver not in DRIVERS:
        raise LaunchError(f"driver:={driver!r}: no driver node of this project takes a hardware interface yet "
                          "(the driver core is a later issue); use driver:=sim (the simulated machine) or "
                          "driver:=external (the rig's driver runs elsewhere and publishes spindle/sample)")
    files = [str(f) for f in params_files if str(f)]

    def node(package, executable, own=None, clock=sim_time):
        values = {"use_sim_time": clock, **(own or {})}
        if executable in MANAGED:
            values["autostart"] = False
        return LaunchedNode(package, executable, [*files, values], executable in MANAGED)
    out = []
    if driver == "sim":
        out.append(node("plant_sim", "spindle_plant", {"lockstep_max_speed": SIM_SPEED}, clock=False))
    out += [node("spindle_control", "runout_reference"), node("spindle_control", "lqg_controller")]
    if with_vision:
        out += [node("vision_ps", "dps_camera"), node("vision_ps", "dps_pipeline"),
                node("defect_analysis", "defect_classifier", {"source": "measured"})]
    return out
