"""The machine's parameter files (``config/*.yaml``, ROS 2's ``--params-file`` format) and what they hold.

Each machine fact has one place: the cutterhead (knife positions, nominal radius) under ``/**`` so that
every node that needs it reads the same list, the simulated knives under ``spindle_plant``, the camera
set-up (rows, axis offset from the cutterhead) in ``camera.yaml``, or ``camera_fast.yaml`` for feeds the
full-height set-up cannot take (a 128-row region of interest and a strobe).  The files are installed to
``share/planer_bringup/config``; :func:`config_file` finds them there through the ament index (what a ROS
user's ``$(find-pkg-share planer_bringup)`` gives), or in the source tree beside this package.

:func:`node_parameters` reads the files as rcl does for one node: ``/**`` first, then the node's own
section (by name, with or without a leading ``/``), later files over earlier ones.  Only the flat form
(no namespaces, no wildcards other than ``/**``) is used here; anything else in a file is refused.
"""
from __future__ import annotations

import os

import yaml

__all__ = ["CONFIG_FILES", "TABLE_8_7_MACHINE", "TABLE_8_6_TWO_KNIFE", "CAMERA", "CAMERA_FAST", "config_dir",
           "config_file", "node_parameters"]

PACKAGE = "planer_bringup"
TABLE_8_7_MACHINE = "table_8_7_machine.yaml"
TABLE_8_6_TWO_KNIFE = "table_8_6_two_knife.yaml"
CAMERA = "camera.yaml"
CAMERA_FAST = "camera_fast.yaml"        # 128 rows and a strobe: feeds of about 1 m/s and more
CONFIG_FILES = (TABLE_8_7_MACHINE, TABLE_8_6_TWO_KNIFE, CAMERA, CAMERA_FAST)


def config_dir() -> str:
    """``share/planer_bringup/config`` of the install that holds this package, else the source tree's."""
    source = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "config")
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        share = os.path.join(get_package_share_directory(PACKAGE), "config")
    except (ImportError, PackageNotFoundError, ValueError):
        share = None
    for candidate in (share, source):
        if candidate and os.path.isdir(candidate):
            return candidate
    raise FileNotFoundError(f"no config directory: neither {share} (install share) nor {source} (source tree)")


def config_file(name: str) -> str:
    """Absolute path of the parameter file ``name`` (one of :data:`CONFIG_FILES`)."""
    if name not in CONFIG_FILES:
        raise ValueError(f"config file {name!r}: expected one of {', '.join(CONFIG_FILES)}")
    return os.path.join(config_dir(), name)


def _sections(path: str) -> dict:
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    out = {}
    for key, body in data.items():
        if not isinstance(body, dict) or set(body) != {"ros__parameters"} or \
                not isinstance(body["ros__parameters"], dict):
            raise ValueError(f"{path}: section {key!r}: expected exactly one mapping 'ros__parameters'")
        # '/**/name': the node of that name in any namespace (one head under /top), as rcl matches it
        name = key if key == "/**" else str(key).removeprefix("/**/").lstrip("/")
        if name != "/**" and ("/" in name or "*" in name):
            raise ValueError(f"{path}: section {key!r}: expected '/**', '/**/<node name>' or a node name "
                             "without namespace")
        out[name] = body["ros__parameters"]
    return out


def node_parameters(files, node: str) -> dict:
    """The parameters the files give node ``node``: ``/**`` then its own section, later files winning.

    Parameters
    ----------
    files : sequence of str
        Parameter file paths, in ``--params-file`` order.
    node : str
        The node's name (``spindle_plant``, ``dps_camera``, ...).

    Returns
    -------
    dict
        name -> value as the YAML gives it.
    """
    out: dict = {}
    for path in files:
        sections = _sections(path)
        out.update(sections.get("/**", {}))
        out.update(sections.get(node, {}))
    return out
