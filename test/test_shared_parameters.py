"""A key of a parameter file's shared block (``/**``) that a node does not use is not a typo: no warning.
A node-specific block's or a ``-p`` typo still is."""
from pathlib import Path

import pytest

from defect_analysis.classifier_node import DefectClassifierNode
from planer_tools.node_main import _warn_unknown_overrides, override_sources

pytestmark = pytest.mark.graph

CONFIG = Path(__file__).resolve().parents[1] / "src" / "planer_bringup" / "config"
MACHINE = [str(CONFIG / "table_8_7_machine.yaml"), str(CONFIG / "camera.yaml")]


class _Log:
    def __init__(self):
        self.warnings = []

    def warning(self, text):
        self.warnings.append(text)


def _warnings(ros_context, args):
    node = DefectClassifierNode(context=ros_context, cli_args=args)
    log = _Log()
    node.get_logger = lambda: log
    try:
        _warn_unknown_overrides(node, ["defect_classifier", *args])
    finally:
        node.destroy_node()
    return log.warnings


def test_the_machine_files_shared_keys_are_accepted_silently(ros_context):
    args = ["--ros-args"] + [a for f in MACHINE for a in ("--params-file", f)]
    assert _warnings(ros_context, args) == []


def test_a_typo_in_a_node_block_or_on_the_command_line_still_warns(ros_context, tmp_path):
    typo = tmp_path / "typo.yaml"
    typo.write_text("defect_classifier:\n  ros__parameters:\n    cutof_mm: 2.0\n")
    args = (["--ros-args"] + [a for f in MACHINE for a in ("--params-file", f)]
            + ["--params-file", str(typo), "-p", "knife_radiuss_mm:=60.0"])
    warnings = _warnings(ros_context, args)
    assert len(warnings) == 1 and warnings[0].startswith("unknown parameter(s) cutof_mm, knife_radiuss_mm ignored")
    assert "knife_positions_counts" not in warnings[0] and "height_px" not in warnings[0]


def test_override_sources_tell_shared_blocks_from_node_blocks(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    a: 1\n    nested: {b: 2}\n"
                 "/top/**:\n  ros__parameters:\n    c: 3\n"
                 "/**/dps_pipeline:\n  ros__parameters:\n    d: 4\n"
                 "other_node:\n  ros__parameters:\n    e: 5\n"
                 "top:\n  dps_pipeline:\n    ros__parameters:\n      f: 6\n"
                 "/*/dps_pip*:\n  ros__parameters:\n    g: 7\n")
    named, shared = override_sources(["x", "--ros-args", "--params-file", str(f), "-p", "h:=1",
                                      "-p", "dps_pipeline:i:=2"], "/top/dps_pipeline")
    assert shared == {"a", "nested.b", "c", "g"}
    assert named == {"d", "f", "h", "i"}                   # "e" is another node's
    named, shared = override_sources(["x", "--ros-args", "--params-file", str(f)], "/dps_pipeline")
    assert shared == {"a", "nested.b"} and named == {"d"}
