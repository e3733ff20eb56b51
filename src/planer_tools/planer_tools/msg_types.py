"""Message types for bag files: a rosbags Typestore with the planer_msgs messages, and their definitions.

The store is ROS 2 Jazzy's (std_msgs, sensor_msgs, diagnostic_msgs, rcl_interfaces, ...) plus every
``planer_msgs/msg/*.msg`` of the installed package (its share directory), else of the source tree.
``msgdef`` is the ``ros2msg`` text rosbag2 embeds in an MCAP schema: the type's own definition, then each
dependency after a ``=====`` line and ``MSG: pkg/msg/Name``, so any reader decodes without the .msg files.
"""
import functools
import glob
import os

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

PACKAGE = "planer_msgs"
MSGDEF_ENCODING = "ros2msg"
_SOURCE_MSG_DIR = os.path.join(os.path.dirname(__file__), "..", "..", PACKAGE, "msg")


def msg_dir() -> str:
    """Where the planer_msgs .msg files are: the installed share directory, else the source tree."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            installed = os.path.join(get_package_share_directory(PACKAGE), "msg")
            if glob.glob(os.path.join(installed, "*.msg")):
                return installed
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    return os.path.normpath(_SOURCE_MSG_DIR)


def project_types(directory: str | None = None) -> dict:
    """rosbags type definitions parsed from every .msg file in ``directory`` (default :func:`msg_dir`)."""
    directory = directory or msg_dir()
    types = {}
    for path in sorted(glob.glob(os.path.join(directory, "*.msg"))):
        name = os.path.splitext(os.path.basename(path))[0]
        with open(path, encoding="utf-8") as f:
            types.update(get_types_from_msg(f.read(), f"{PACKAGE}/msg/{name}"))
    if not types:
        raise FileNotFoundError(f"no {PACKAGE} .msg files in {directory}")
    return types


@functools.lru_cache(maxsize=1)
def typestore():
    """The Jazzy typestore with every planer_msgs message registered (built once per process)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(project_types())
    return store


def normalized(typename: str) -> str:
    """``pkg/msg/Name`` for a graph type name (``pkg/msg/Name``) or a short one (``pkg/Name``)."""
    parts = typename.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else typename


def known(typename: str) -> bool:
    return normalized(typename) in typestore().fielddefs


def msgdef(typename: str) -> tuple[str, str]:
    """(definition text with its dependencies, encoding ``ros2msg``) as rosbag2 embeds it in MCAP."""
    text, _digest = typestore().generate_msgdef(normalized(typename), ros_version=2)
    return text, MSGDEF_ENCODING
