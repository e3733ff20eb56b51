"""planer-echo and planer-topics against live publishers, run as the user runs them (subprocesses)."""
import os
import subprocess

import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile

from planer_msgs.msg import RunoutReference, SpindleSample

pytestmark = pytest.mark.graph


def _run(args, env, timeout_s=30):
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout_s)


def test_echo_prints_in_ros2_topic_echo_shape(ros_context, spin_nodes, ros_env):
    node = rclpy.create_node("echo_source", context=ros_context)
    pub = node.create_publisher(SpindleSample, "/test/echo_sample", 10)
    sample = SpindleSample(sample_index=7, encoder_count=1234, index_seen=True, angle_rad=3.5, eddy_a_um=-1.25)
    node.create_timer(0.02, lambda: pub.publish(sample))
    spin_nodes(node)
    out = _run(["planer-echo", "/test/echo_sample", "--count", "2"], ros_env)
    assert out.returncode == 0, out.stderr
    blocks = [b for b in out.stdout.split("---\n") if b.strip()]
    assert len(blocks) == 2
    lines = blocks[0].splitlines()
    assert "sample_index: 7" in lines
    assert "header:" in lines and "  stamp:" in lines and "    sec: 0" in lines  # nested messages indented two spaces
    assert "encoder_count: 1234" in lines
    assert "index_seen: true" in lines
    assert "eddy_a_um: -1.25" in lines


def test_echo_receives_transient_local_reference_published_before_it_started(ros_context, spin_nodes, ros_env):
    node = rclpy.create_node("echo_latched", context=ros_context)
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(RunoutReference, "/test/echo_reference", qos)
    pub.publish(RunoutReference(revision=3, runout_um=[0.0, -12.0, -2.0, 1.0]))
    spin_nodes(node)
    out = _run(["planer-echo", "/test/echo_reference", "--once"], ros_env)
    assert out.returncode == 0, out.stderr
    assert "revision: 3" in out.stdout
    assert "runout_um:\n- 0.0\n- -12.0\n- -2.0\n- 1.0" in out.stdout


def test_echo_unknown_topic_is_one_line_exit_2(ros_env):
    out = _run(["planer-echo", "/no/such/topic", "--wait-s", "0.5"], ros_env)
    assert out.returncode == 2
    assert out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1
    assert "unknown topic '/no/such/topic'" in out.stderr


def test_echo_bad_flag_is_one_line_exit_2(ros_env):
    out = _run(["planer-echo", "/x", "--count", "many"], ros_env)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and "--count" in out.stderr


@pytest.mark.realtime
def test_topics_lists_type_and_measured_rate(ros_context, spin_nodes, ros_env):
    node = rclpy.create_node("topics_source", context=ros_context)
    pub = node.create_publisher(SpindleSample, "/test/rate_sample", 10)
    node.create_timer(0.01, lambda: pub.publish(SpindleSample()))  # 100 Hz
    spin_nodes(node)
    out = _run(["planer-topics", "--discover-s", "3.0", "--measure-s", "2.0"], ros_env)   # discovery: not the test
    assert out.returncode == 0, out.stderr
    row = next(line for line in out.stdout.splitlines() if line.startswith("/test/rate_sample"))
    fields = row.split()
    assert fields[1] == "planer_msgs/msg/SpindleSample"
    assert fields[2] == "1"  # one publisher
    assert 60.0 < float(fields[4]) < 130.0, row


def test_unknown_make_target_is_one_line_exit_2():
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    out = subprocess.run(["make", "-C", str(root), "--no-print-directory", "frobnicate"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    known = "(known: test test-fast test-scenario test-graph test-realtime lint demo bench soak results build clean)"
    assert len(lines) == 1 and f"unknown target 'frobnicate' {known}" in lines[0]


def test_a_second_set_up_installs_and_builds_nothing():
    """`make test` ran the set-up just now: run again with nothing changed, it must neither reinstall
    (the bootstrap's stamp matches, it prints nothing) nor rebuild (the build stamp is up to date)."""
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    assert (root / ".venv" / ".planer-bootstrap").is_file(), \
        "no .venv/.planer-bootstrap: run the tests through `make test`"
    boot = subprocess.run([str(root / "tools" / "bootstrap.sh")], capture_output=True, text=True, timeout=60)
    assert boot.returncode == 0 and boot.stdout == "" and boot.stderr == "", boot.stderr
    build = subprocess.run(["make", "-C", str(root), "-q", "--no-print-directory", "install/.planer-built"],
                           capture_output=True, text=True, timeout=60)
    assert build.returncode == 0, "make considers the build out of date after `make test` built it"


@pytest.mark.parametrize("exe, parameter", [("spindle_plant", "rpm"), ("replay", "log_path"),
                                             ("lqg_controller", "alpha"), ("dps_camera", "source"),
                                             ("defect_classifier", "cutoff_mm")])
def test_node_executables_list_their_parameters_on_help(exe, parameter):
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {exe} [--ros-args") and f"-p {parameter}:=" in out.stdout


def test_a_misspelt_parameter_is_named_not_silently_ignored():
    proc = subprocess.Popen(["zero_controller", "--ros-args", "-p", "rpmm:=3000.0"], stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))   # this worker's own domain
    try:
        line = proc.stderr.readline()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert "unknown parameter(s) rpmm ignored" in line
    assert proc.returncode == 0     # SIGTERM is a clean stop


@pytest.mark.parametrize("argv, says", [
    (["spindle_plant", "--ros-args", "-p", "rpm:=abc"], "SpindlePlantNode: parameter rpm = 'abc': expected a number"),
    (["spindle_plant", "--ros-args", "-p", "knife_radii_mm:=[]"], "parameter knife_radii_mm has no value"),
    (["spindle_plant", "--ros-args", "-p", "imbalance_mass_g:=1e9"],
     "imbalance_mass_g = 1000000000.0: expected 0..500"),
    (["lqg_controller", "--ros-args", "-p", "voltage_limit_v:=200.0"], "voltage_limit_v = 200.0: expected 0..150"),
    (["lqg_controller", "--ros-args", "-p", "rpm:=nan"], "parameter rpm = nan: expected 600..6000"),
    (["zero_controller", "--ros-args", "-p"], "zero_controller: bad ROS arguments:"),
    (["zero_controller", "--ros-args", "--params-file", "/nonexistent.yaml"], "zero_controller: bad ROS arguments:"),
])
def test_bad_node_parameters_are_one_line_and_exit_2(argv, says, ros_env):
    out = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert out.stderr.count("\n") == 1 and says in out.stderr and "Traceback" not in out.stderr, out.stderr


def test_parameters_typed_as_users_type_them_are_taken(ros_context):
    """-p rpm:=3000 (an integer) for a double, [60, 60, 60, 60] for a double array."""
    from rclpy.parameter import Parameter
    from plant_sim.spindle_plant_node import SpindlePlantNode
    node = SpindlePlantNode(context=ros_context, parameter_overrides=[
        Parameter("rpm", value=2000), Parameter("knife_radii_mm", value=[60, 60, 60, 60]),
        Parameter("surface_revs", value=0)])
    try:
        assert node.get_parameter("rpm").value == 2000.0 and isinstance(node.get_parameter("rpm").value, float)
        assert node.get_parameter("knife_radii_mm").value == [60.0] * 4
    finally:
        node.destroy_node()


def test_sigterm_stops_a_busy_graph_cleanly(ros_env, ros_context):
    """Plant, controller, camera and pipeline at work (the camera renders and publishes megabyte frames):
    SIGTERM lands mid-publish, yet each process ends with exit 0 and no traceback (no RCLError from a
    publish into a context that is shutting down). The signal goes once every node is on the graph and the
    camera publishes (a process still importing would die of the default handler, which is not the test)."""
    import signal
    import time
    from planer_msgs.msg import PhotometricFrame
    from planer_tools import contract
    procs = [subprocess.Popen(argv, env=ros_env, stderr=subprocess.PIPE, text=True)
             for argv in (["spindle_plant", "--ros-args", "-p", "rpm:=1000.0", "-p", "lockstep_max_speed:=1.0"],
                          ["zero_controller"], ["dps_camera", "--ros-args", "-p", "height_px:=256"],
                          ["dps_pipeline", "--ros-args", "-p", "height_px:=256"])]
    from rclpy.executors import SingleThreadedExecutor
    watcher = rclpy.create_node("sigterm_watcher", context=ros_context)
    frames = []
    watcher.create_subscription(PhotometricFrame, contract.PHOTOMETRIC_FRAME, frames.append, contract.SENSOR_FRAMES)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(watcher)
    try:
        deadline = time.monotonic() + 120.0
        while len(frames) < 2 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert len(frames) >= 2, "the camera published no frames within 120 s"
        time.sleep(2.0)          # busy: frames, samples and commands in flight
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        results = [(p.wait(timeout=20), p.stderr.read()) for p in procs]
        executor.shutdown()
        watcher.destroy_node()
    for code, err in results:
        assert code == 0 and "Traceback" not in err, err
