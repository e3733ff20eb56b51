"""What the commands say when the input is wrong: one line, the prefix once, exit 2, and nothing half-written."""
import subprocess
import sys

import pytest

pytestmark = pytest.mark.graph


def _run(argv, env, timeout_s=60):
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.parametrize("argv", [
    ["planer-diagnose", "--bogus"], ["planer-surface", "--bogus"], ["planer-machine", "--bogus"],
    ["planer-ps", "--bogus"], ["planer-echo", "--bogus"], ["planer-topics", "--bogus"],
    ["planer-identify", "--bogus"], ["planer-param", "--bogus"], ["planer-record", "--bogus"],
    ["planer-record-csv", "--bogus"],
    [sys.executable, "-m", "vision_ps.sample_frames"], [sys.executable, "-m", "defect_analysis.heldout", "--bogus"],
])
def test_a_bad_flag_is_one_line_with_the_prefix_once(argv, ros_env):
    out = _run(argv, ros_env)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    prefix = lines[0].split(": ", 1)[0] + ": "
    assert lines[0].count(prefix) == 1, lines[0]


@pytest.mark.parametrize("argv", [
    ["planer-surface", "--knives", "4", "--radii-mm", "75", "--feed-mm-s", "200", "--rpm", "3000",
     "--csv", "{bad}/s.csv"],
    ["planer-record-csv", "{bad}/log.csv", "--wait-s", "0.5"],
    ["planer-record", "{bad}/bag", "--all"],
    [sys.executable, "-m", "vision_ps.sample_frames", "{bad}/frames"],
    ["planer-diagnose", "{bad}/p.csv", "--knives", "4", "--rpm", "3000", "--feed-mm-s", "200", "--png", "{bad}/d.png"],
])
def test_a_bad_output_folder_is_exit_2_and_names_it(argv, tmp_path, ros_env):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder\n")
    bad = str(blocker / "sub")                 # under a regular file: no user (root included) can write there
    out = _run([a.replace("{bad}", bad) for a in argv], ros_env)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert bad in out.stderr


def test_a_failed_recording_leaves_no_file_and_an_old_log_untouched(tmp_path, ros_env):
    new = tmp_path / "new.csv"
    out = _run(["planer-record-csv", str(new), "--wait-s", "0.5"], ros_env)   # no sample publisher in this domain
    assert out.returncode == 2 and "no sample" in out.stderr, out.stderr
    assert not new.exists() and list(tmp_path.iterdir()) == []
    old = tmp_path / "old.csv"
    old.write_text("time_s,encoder_count,index_seen,eddy_a_um,eddy_b_um,spindle_speed_rpm\n0.0,0,0,0.0,0.0,3000.0\n")
    before = old.read_text()
    assert _run(["planer-record-csv", str(old), "--wait-s", "0.5"], ros_env).returncode == 2
    assert old.read_text() == before and sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]


def test_a_yaml_boolean_for_a_string_parameter_shows_what_was_typed(ros_env):
    out = _run(["lqg_controller", "--ros-args", "-p", "watchdog_clock:=off"], ros_env)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "watchdog_clock = 'off'" in out.stderr and "False" not in out.stderr, out.stderr


def test_a_boolean_for_a_string_parameter_not_from_the_command_line_says_so(ros_context):
    from rclpy.parameter import Parameter
    from spindle_control.lqg_controller_node import LqgControllerNode
    with pytest.raises(ValueError, match="a boolean was given where a string was expected"):
        LqgControllerNode(context=ros_context, parameter_overrides=[Parameter("watchdog_clock", value=False)])


def test_enumerated_fields_are_printed_with_their_names():
    from planer_msgs.msg import ControllerStatus, RunoutReference, SpindleSample
    from planer_tools.msg_format import format_message
    lines = format_message(ControllerStatus(mode=ControllerStatus.MODE_TRACKING)).splitlines()
    assert "mode: 2 (tracking)" in lines
    lines = format_message(RunoutReference(source=1, pulse_shape=0)).splitlines()
    assert "source: 1 (vision)" in lines and "pulse_shape: 0 (rectangular)" in lines
    assert "encoder_count: 7" in format_message(SpindleSample(encoder_count=7)).splitlines()  # no constants: bare
