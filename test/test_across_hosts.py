"""Two test hosts (network namespaces joined by a veth pair): the plant in one, the controller in the other.

DDS discovery is limited to the veth subnet (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET inside namespaces whose
only interfaces are lo and the veth end) and Fast DDS is forced onto UDPv4, so the loop really crosses the
link rather than shared memory. Addresses are link-local and exist only inside the namespaces.
"""
import json
import os
import pathlib
import shutil
import subprocess
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.realtime,
              pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None,
                                 reason="needs root and iproute2 to create network namespaces")]


def _ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    tag = f"{os.getpid() % 100000}"
    plant_ns, ctrl_ns = f"planer_plant_{tag}", f"planer_ctrl_{tag}"
    hosts = {plant_ns: "169.254.77.1", ctrl_ns: "169.254.77.2"}
    try:
        for ns in hosts:
            _ip("netns", "add", ns)
        _ip("link", "add", f"pv{tag}", "type", "veth", "peer", "name", f"cv{tag}")
        for ns, dev in ((plant_ns, f"pv{tag}"), (ctrl_ns, f"cv{tag}")):
            _ip("link", "set", dev, "netns", ns)
            _ip("-n", ns, "addr", "add", f"{hosts[ns]}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "multicast", "on")
        yield plant_ns, ctrl_ns
    finally:
        for ns in hosts:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        leftover = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert plant_ns not in leftover and ctrl_ns not in leftover


def test_loop_closes_across_two_hosts_and_round_trip_is_measured(two_hosts, ros_env):
    plant_ns, ctrl_ns = two_hosts
    env = dict(ros_env, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    controller = subprocess.Popen(["ip", "netns", "exec", ctrl_ns, "zero_controller"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        probe = subprocess.run(["ip", "netns", "exec", plant_ns, "python", str(ROOT / "test" / "netns_plant_probe.py"),
                                "2000"], env=env, capture_output=True, text=True, timeout=120)
    finally:
        controller.terminate()
        controller.wait(timeout=10)
    assert probe.returncode == 0, probe.stderr
    result = json.loads(probe.stdout.strip().splitlines()[-1])
    assert result["finished"], result
    assert result["missed"] == 0, result          # every sample answered across the link
    assert result["stale_commands"] == 0
    round_trip_us = 1e6 * result["elapsed_s"] / result["round_trips"]
    print(f"round trip across the veth link: {round_trip_us:.0f} us ({result['round_trips']} samples)")
    assert round_trip_us < 50_000  # sanity: a closed loop, not the 0.5 s lock-step timeout path


def test_default_discovery_does_not_reach_the_other_host(two_hosts, ros_env):
    """With the project's LOCALHOST default, a plant in one namespace never sees the other's controller."""
    plant_ns, ctrl_ns = two_hosts
    env = dict(ros_env, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    controller = subprocess.Popen(["ip", "netns", "exec", ctrl_ns, "zero_controller"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        out = subprocess.run(["ip", "netns", "exec", plant_ns, "planer-topics", "--discover-s", "2",
                              "--measure-s", "0.2"], env=env, capture_output=True, text=True, timeout=60)
    finally:
        controller.terminate()
        controller.wait(timeout=10)
    assert out.returncode == 0, out.stderr
    assert "/spindle/command" not in out.stdout and "/spindle/sample" not in out.stdout
