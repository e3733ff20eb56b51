"""config/diagnostics.yaml is a diagnostic_aggregator aggregator_node parameter file whose analyzers take every
status the machine's nodes publish, each in exactly one place."""
import re
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[1] / "config" / "diagnostics.yaml"
GENERIC, GROUP = "diagnostic_aggregator/GenericAnalyzer", "diagnostic_aggregator/AnalyzerGroup"
MATCHERS = ("startswith", "contains", "name", "expected", "regex")
GENERIC_KEYS = {"type", "path", "timeout", "num_items", "discard_stale", "remove_prefix", "find_and_remove_prefix",
                *MATCHERS}


def _statuses():
    """Every "<node>: <task>" the nodes publish, from their own constants."""
    from defect_analysis import classifier_node
    from planer_tools.diagnostics import status_name
    from plant_sim import spindle_plant_node
    from spindle_control import lqg_controller_node, runout_reference_node
    from vision_ps import camera_node, pipeline_node, runout_corrector_node
    tasks = {"spindle_plant": spindle_plant_node.DIAGNOSTIC_TASK, "lqg_controller": lqg_controller_node.DIAGNOSTIC_TASK,
             "runout_reference": runout_reference_node.DIAGNOSTIC_TASK, "dps_camera": camera_node.DIAGNOSTIC_TASK,
             "dps_pipeline": pipeline_node.DIAGNOSTIC_TASK, "runout_corrector": runout_corrector_node.DIAGNOSTIC_TASK,
             "defect_classifier": classifier_node.DIAGNOSTIC_TASK, "zero_controller": "answers", "replay": "playback"}
    return [status_name(node, task) for node, task in tasks.items()]


def _generic(tree, path=""):
    """(path, analyzer) of every GenericAnalyzer, checking each analyzer's form on the way."""
    for key, a in tree.items():
        if key in ("path", "pub_rate", "other_as_errors", "history_depth", "critical"):
            continue
        assert isinstance(a, dict) and a.get("type") in (GENERIC, GROUP) and isinstance(a.get("path"), str), key
        here = f"{path}/{a['path']}"
        if a["type"] == GROUP:
            assert set(a) == {"type", "path", "analyzers"}, key
            yield from _generic(a["analyzers"], here)
        else:
            assert set(a) <= GENERIC_KEYS and any(a.get(m) for m in MATCHERS), key
            assert all(isinstance(a.get(m, []), list) for m in MATCHERS), key
            yield here, a


def _matches(a, name):
    return (any(name.startswith(s) for s in a.get("startswith", ())) or any(s in name for s in a.get("contains", ()))
            or name in a.get("name", ()) or name in a.get("expected", ())
            or any(re.fullmatch(r, name) for r in a.get("regex", ())))


def test_every_status_is_taken_by_exactly_one_analyzer():
    tree = yaml.safe_load(CONFIG.read_text())
    assert list(tree) == ["analyzers"] and list(tree["analyzers"]) == ["ros__parameters"]   # the node's name
    params = tree["analyzers"]["ros__parameters"]
    assert params["path"] == "Planer" and params["pub_rate"] > 0
    analyzers = list(_generic(params))
    for name in _statuses():
        taken = [path for path, a in analyzers if _matches(a, name)]
        assert len(taken) == 1, f"{name!r}: taken by {taken or 'no analyzer'}"
    assert "/Spindle/Driver" in dict(analyzers) and "/Spindle/Controller" in dict(analyzers)
