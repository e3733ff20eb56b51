"""Every package.xml declares what its package imports.

Pure parsing, no ROS: each .py under src/<pkg>/<pkg>/ and src/<pkg>/test/ is read with ``ast``, every import
counted wherever it is (module level, inside functions, under ``try``), also ``importlib.import_module("...")``
and ``__import__("...")`` with a literal name.  The top-level module is mapped to its package.xml key: the
standard library needs none, a ROS or workspace package is its own key, a third-party module its rosdep key
(THIRD_PARTY).  The package's code needs ``depend`` or ``exec_depend``; its tests may also use ``test_depend``.
A failure names the package, the file and line, the module and the missing key.
"""
import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

# Third-party import name -> rosdep key (ros/rosdistro rosdep/python.yaml).
THIRD_PARTY = {
    "cv2": "python3-opencv",
    "hypothesis": "python3-hypothesis",
    "matplotlib": "python3-matplotlib",
    "numpy": "python3-numpy",
    "pytest": "python3-pytest",
    "scipy": "python3-scipy",
    "setuptools": "python3-setuptools",
    "tqdm": "python3-tqdm",
    "yaml": "python3-yaml",
    # Not in rosdep for Python 3 (python.yaml has only the Python 2 era python-control-pip, and nothing for
    # EMD-signal): keys after that file's "<name>-pip" convention; the venv installs both from
    # tools/requirements-sci*.lock.
    "control": "python3-control-pip",
    "PyEMD": "python3-emd-signal-pip",
    # Not in rosdep at all (pure-Python libraries from PyPI, pinned in tools/requirements-sci*.lock):
    # keys by the same convention.
    "rosbags": "python3-rosbags-pip",
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip",
    "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets",
}
# ROS 2 packages the code may import (each its own key); workspace packages are found in src/.
ROS_PACKAGES = {"ament_index_python", "builtin_interfaces", "diagnostic_msgs", "launch", "launch_ros", "lifecycle_msgs",
                "rcl_interfaces", "rclpy", "rosgraph_msgs", "sensor_msgs", "std_msgs"}
RUNTIME_TAGS = ("depend", "exec_depend")
TEST_TAGS = RUNTIME_TAGS + ("test_depend",)


def workspace_packages() -> dict:
    """name -> folder, for every src/*/package.xml."""
    return {ET.parse(x).getroot().findtext("name"): x.parent for x in sorted(SRC.glob("*/package.xml"))}


def declared(package_xml: Path, tags) -> set:
    root = ET.parse(package_xml).getroot()
    return {e.text.strip() for tag in tags for e in root.iter(tag) if e.text}


def imports(source: str, filename: str = "<string>"):
    """(line, top-level module) of every absolute import in source, wherever it is."""
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name.split(".")[0]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                yield node.lineno, node.module.split(".")[0]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
            if name in ("import_module", "__import__") and not node.args[0].value.startswith("."):
                yield node.lineno, node.args[0].value.split(".")[0]


def key_of(module: str, workspace) -> str | None:
    """The package.xml key a module needs; None for the standard library; KeyError if unknown."""
    if module in sys.stdlib_module_names:
        return None
    if module in THIRD_PARTY:
        return THIRD_PARTY[module]
    if module in ROS_PACKAGES or module in workspace:
        return module
    raise KeyError(module)


def problems(package: str, folder: Path, workspace) -> list:
    runtime, test = declared(folder / "package.xml", RUNTIME_TAGS), declared(folder / "package.xml", TEST_TAGS)
    out = []
    for sub, allowed, tags, tag in ((folder / package, runtime, "depend or exec_depend", "exec_depend"),
                                    (folder / "test", test, "exec_depend or test_depend", "test_depend")):
        local = {p.stem for p in sub.glob("*.py")} if sub.name == "test" else set()   # conftest, helpers
        for path in sorted(sub.rglob("*.py")):
            rel, seen = path.relative_to(ROOT), set()
            for line, module in sorted(imports(path.read_text(encoding="utf-8"), str(path))):
                if module == package or module in local or module in seen:
                    continue
                seen.add(module)   # the first line of each module in each file
                try:
                    key = key_of(module, workspace)
                except KeyError:
                    out.append(f"{rel}:{line}: {package} imports {module}, which this test does not know: "
                               f"add it to THIRD_PARTY (with its rosdep key) or ROS_PACKAGES in {__file__}")
                    continue
                if key is not None and key not in allowed:
                    out.append(f"{rel}:{line}: {package} imports {module} but its package.xml does not declare "
                               f"{key!r} ({tags}): add <{tag}>{key}</{tag}> to "
                               f"{(folder / 'package.xml').relative_to(ROOT)}")
    return out


PYTHON_PACKAGES = sorted(name for name, folder in workspace_packages().items() if (folder / name).is_dir())


def test_every_python_package_is_checked():
    assert PYTHON_PACKAGES == ["defect_analysis", "planer_bringup", "planer_tools", "plant_sim", "spindle_control",
                               "vision_ps"]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_package_xml_declares_every_import(package):
    workspace = workspace_packages()
    found = problems(package, workspace[package], workspace)
    assert not found, f"{len(found)} undeclared import(s) of {package}:\n" + "\n".join(found)


def test_the_parser_sees_imports_in_functions_and_import_module_strings():
    source = '''
import os.path
from numpy import linalg
from . import sibling
def f():
    import cv2
    try:
        from plant_sim.ecat import x
    except ImportError:
        pass
    return importlib.import_module("scipy.signal"), __import__("yaml"), import_module(name)
'''
    assert sorted(m for _, m in imports(source)) == ["cv2", "numpy", "os", "plant_sim", "scipy", "yaml"]
    assert dict((m, n) for n, m in imports(source))["cv2"] == 6


def test_a_missing_dependency_is_named_with_file_line_and_key(tmp_path, monkeypatch):
    pkg = tmp_path / "src" / "demo_pkg"
    (pkg / "demo_pkg").mkdir(parents=True)
    (pkg / "test").mkdir()
    (pkg / "package.xml").write_text("<package format='3'><name>demo_pkg</name>"
                                     "<exec_depend>rclpy</exec_depend><test_depend>python3-pytest</test_depend>"
                                     "</package>")
    (pkg / "demo_pkg" / "node.py").write_text("import rclpy\n\ndef f():\n    import numpy\n")
    (pkg / "test" / "test_node.py").write_text("import pytest\nimport helpers\n")
    (pkg / "test" / "helpers.py").write_text("")
    monkeypatch.setitem(problems.__globals__, "ROOT", tmp_path)
    found = problems("demo_pkg", pkg, {"demo_pkg": pkg})
    assert found == ["src/demo_pkg/demo_pkg/node.py:4: demo_pkg imports numpy but its package.xml does not "
                     "declare 'python3-numpy' (depend or exec_depend): add <exec_depend>python3-numpy"
                     "</exec_depend> to src/demo_pkg/package.xml"]


# The layering: planer_msgs <- planer_tools <- {plant_sim, spindle_control, vision_ps, defect_analysis}
# <- planer_bringup.  Between the middle packages one edge is kept: vision_ps and defect_analysis use
# plant_sim's surface simulator to make synthetic inputs (sample frames for the camera's folder source,
# the classifier's training profiles); nothing of theirs needs the plant at run time on a machine.
LAYER_ALLOWS = {
    "planer_tools": {"planer_msgs"},
    "plant_sim": {"planer_msgs", "planer_tools"},
    "spindle_control": {"planer_msgs", "planer_tools"},
    "vision_ps": {"planer_msgs", "planer_tools", "plant_sim"},
    "defect_analysis": {"planer_msgs", "planer_tools", "plant_sim"},
    "planer_bringup": {"planer_msgs", "planer_tools", "plant_sim", "spindle_control", "vision_ps",
                       "defect_analysis"},
}
# what a package's tests may import beyond its code's layer (test_depend only)
TEST_ALLOWS = {"spindle_control": {"plant_sim"}}


def layering_problems(package: str, folder: Path, workspace) -> list:
    out = []
    for sub, allowed in ((folder / package, LAYER_ALLOWS[package]),
                         (folder / "test", LAYER_ALLOWS[package] | TEST_ALLOWS.get(package, set()))):
        for path in sorted(sub.rglob("*.py")) if sub.is_dir() else ():
            for line, module in imports(path.read_text(encoding="utf-8"), str(path)):
                if module in workspace and module != package and module not in allowed:
                    out.append(f"{path.relative_to(folder.parent)}:{line}: {package} imports {module}, above or "
                               f"beside it in the layering (allowed: {', '.join(sorted(allowed)) or 'none'})")
    return out


def test_every_package_has_a_layer():
    assert set(LAYER_ALLOWS) == set(PYTHON_PACKAGES)


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_packages_depend_downwards_only(package):
    workspace = workspace_packages()
    found = layering_problems(package, workspace[package], workspace)
    assert not found, f"{len(found)} import(s) against the layering:\n" + "\n".join(found)


def test_the_layering_check_sees_an_upward_import(tmp_path):
    pkg = tmp_path / "spindle_control"
    (pkg / "spindle_control").mkdir(parents=True)
    (pkg / "spindle_control" / "x.py").write_text("def f():\n    from planer_bringup import scenarios\n")
    found = layering_problems("spindle_control", pkg, {"planer_bringup": pkg, "spindle_control": pkg})
    assert len(found) == 1 and found[0].startswith("spindle_control/spindle_control/x.py:2: spindle_control imports "
                                                   "planer_bringup")
