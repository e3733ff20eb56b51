"""planer-diagnostics: the latest status of every node on /diagnostics, one line each (run as a subprocess,
``python -m planer_tools.diagnostics_cli``, since the console script exists only after a rebuild)."""
import subprocess
import sys

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

from planer_tools import contract
from planer_tools.diagnostics import Latest, table_lines
from planer_tools.diagnostics_cli import main
from spindle_control.lqg_controller_node import LqgControllerNode

pytestmark = pytest.mark.graph

CLI = [sys.executable, "-m", "planer_tools.diagnostics_cli"]


def _run(args, env, timeout_s=30):
    return subprocess.run(CLI + args, env=env, capture_output=True, text=True, timeout=timeout_s)


def _fake_reporter(context):
    """A node whose 'fake: sensor' went from ERROR to WARN, plus an OK 'fake: link' (hardware_id empty)."""
    node = rclpy.create_node("fake_reporter", context=context)
    pub = node.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
    sent = [0]

    def tick():
        level, message = (DiagnosticStatus.ERROR, "overheated") if sent[0] == 0 else (DiagnosticStatus.WARN, "warm")
        pub.publish(DiagnosticArray(status=[
            DiagnosticStatus(level=level, name="fake: sensor", hardware_id="fake-1", message=message),
            DiagnosticStatus(level=DiagnosticStatus.OK, name="fake: link", message="up")]))
        sent[0] += 1
    node.create_timer(0.2, tick)
    return node


def test_once_prints_one_line_per_status_latest_wins(ros_context, spin_nodes, ros_env):
    ctl = LqgControllerNode(context=ros_context)       # no samples: its diagnostic is STALE
    spin_nodes(ctl, _fake_reporter(ros_context))
    out = _run(["--once", "--timeout", "10"], ros_env)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 3, out.stdout
    by_name = {line.split("  ")[0].strip(): line.split() for line in lines}
    assert set(by_name) == {"fake: link", "fake: sensor", "lqg_controller: control"}
    assert by_name["fake: sensor"][2:] == ["WARN", "warm"]
    assert by_name["fake: link"][2:] == ["OK", "up"]
    assert by_name["lqg_controller: control"][2:] == ["STALE", "idle:", "no", "sample", "yet"]


@pytest.mark.realtime
def test_watching_prints_the_table_every_second_until_the_timeout(ros_context, spin_nodes, ros_env):
    spin_nodes(_fake_reporter(ros_context))
    out = _run(["--timeout", "4.5"], ros_env)
    assert out.returncode == 0, out.stderr
    tables = [t for t in out.stdout.split("--- ") if t.strip()]
    assert 3 <= len(tables) <= 5, out.stdout     # about one a second (discovery may delay the first ones)
    assert ["fake:", "sensor", "WARN", "warm"] in [line.split() for line in tables[-1].splitlines()], out.stdout


def test_nothing_on_diagnostics_is_one_line_exit_1(ros_env):
    out = _run(["--once", "--timeout", "0.5"], ros_env)
    assert out.returncode == 1 and out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "no status on /diagnostics within 0.5 s" in out.stderr


@pytest.mark.parametrize("argv, says", [
    (["--timeout", "0"], "--timeout 0: expected 0 < seconds"),
    (["--timeout", "nan"], "--timeout nan"),
    (["--timeout", "soon"], "--timeout"),
    (["--stale-s", "-1"], "--stale-s -1"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["lqg_controller"], "unrecognized arguments: lqg_controller"),
])
def test_bad_arguments_are_one_line_exit_2(argv, says, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:    # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and says in err and err.startswith("planer-diagnostics: ")


def test_bad_arguments_exit_2_as_a_command(ros_env):
    out = _run(["--timeout", "-3"], ros_env)
    assert out.returncode == 2 and out.stdout == "" and len(out.stderr.strip().splitlines()) == 1


def test_table_lines_align_and_mark_silent_statuses_stale():
    latest = {"b: x": Latest("b: x", 2, "broken", "", 10.0),
              "a: long name": Latest("a: long name", 0, "fine", "", 14.0)}
    assert table_lines(latest) == ["a: long name  OK     fine", "b: x          ERROR  broken"]
    assert table_lines(latest, now_s=15.0, stale_after_s=3.0)[1] == \
        "b: x          STALE  no update for 5 s (last: ERROR, broken)"


def test_once_shows_the_vision_classifier_and_reference_nodes(ros_context, spin_nodes, ros_env):
    from defect_analysis.classifier_node import DefectClassifierNode
    from spindle_control.runout_reference_node import RunoutReferenceNode
    from vision_ps.pipeline_node import DpsPipelineNode
    from vision_ps.runout_corrector_node import RunoutCorrectorNode
    spin_nodes(DpsPipelineNode(context=ros_context), RunoutCorrectorNode(context=ros_context),
               DefectClassifierNode(context=ros_context), RunoutReferenceNode(context=ros_context))
    out = _run(["--once", "--timeout", "10"], ros_env)
    assert out.returncode == 0, out.stderr
    by_name = {line.split("  ")[0].strip(): line.split()[2] for line in out.stdout.splitlines()}
    assert by_name == {"dps_pipeline: pipeline": "OK", "runout_corrector: correction": "OK",
                       "defect_classifier: classification": "OK", "runout_reference: reference": "OK"}, out.stdout
