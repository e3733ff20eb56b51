"""A dps_pipeline process SIGKILLed mid-pass (holding the first frame of a pair) and restarted: the new
process skips its first frame (no partner: the one before it went to the dead process), counts the skip
with its reason, and from the next pair on publishes measured profiles identical to the ones the first
process made from the same images; nothing is published from half pairs."""
import math
import signal
import subprocess
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from planer_msgs.msg import PhotometricFrame, SurfaceProfile
from planer_tools import contract
from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
from vision_ps import camera_sim as cs
from vision_ps.camera_node import frame_message
import pytest

pytestmark = pytest.mark.graph

ROWS = 64


class Camera(Node):
    """The camera's side: publishes frames; watches measured profiles and the pipeline's diagnostics."""

    def __init__(self, context):
        super().__init__("camera_script", context=context)
        self.frame_pub = self.create_publisher(PhotometricFrame, contract.PHOTOMETRIC_FRAME, contract.SENSOR_FRAMES)
        self.profiles, self.diagnostics = [], []
        self.create_subscription(SurfaceProfile, contract.MEASURED_PROFILE, self.profiles.append, contract.RESULTS)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diag, 10)

    def _on_diag(self, msg):
        for s in msg.status:
            if s.name == "dps_pipeline: pipeline":
                self.diagnostics.append({kv.key: kv.value for kv in s.values})

    def pipeline_subscribers(self):
        return {bytes(i.endpoint_gid) for i in self.get_subscriptions_info_by_topic(contract.PHOTOMETRIC_FRAME)}


def _images(n):
    """n consecutive camera frames of one pass: light i % 2, the table one trigger step further each."""
    counts = [60, 560, 1060, 1560]
    angles = [2 * math.pi * (c - counts[0]) / 2000 for c in counts]
    surf = simulate_surface(CuttingParams((60.0,) * 4, 133.0, 1000.0), revs=9, knife_angles_rad=angles)
    x, h = resample_uniform(surf, 0.005)
    cam = cs.CameraConfig(height_px=ROWS)
    sim = cs.CameraSim(cs.make_scene(x, h, camera=cam, seed=5), cam, seed=6)
    count = int(x.mean() / cam.mm_per_count)
    step = cs.trigger_step_counts(133.0, cam)
    return [sim.frame(count + i * step, i % 2) for i in range(n)], cam


def test_killed_pipeline_restarts_skips_its_first_frame_and_measures_again(ros_context, spin_nodes, wait_for,
                                                                           ros_env):
    images, cam = _images(7)
    camera = Camera(ros_context)
    spin_nodes(camera)
    args = ["dps_pipeline", "--ros-args", "-p", f"height_px:={ROWS}", "-p", f"px_per_count:={cam.px_per_count}",
            "-p", "knife_radius_mm:=60.0", "-p", "profile_every_pairs:=1"]

    def diag_with(**want):
        return lambda: any(all(d.get(k) == str(v) for k, v in want.items()) for d in camera.diagnostics)

    def send(index, image, profiles_after):
        camera.frame_pub.publish(frame_message(image, index))
        wait_for(lambda: len(camera.profiles) >= profiles_after, timeout_s=30, what=f"profile after frame {index}")

    first = subprocess.Popen(args, env=ros_env, stderr=subprocess.PIPE, text=True)
    second = None
    try:
        wait_for(lambda: camera.pipeline_subscribers() and diag_with(frames=0)(), timeout_s=30,
                 what="first pipeline up")
        dead = camera.pipeline_subscribers()
        camera.frame_pub.publish(frame_message(images[0], 0))            # first of the pass: no partner
        wait_for(diag_with(frames=1, skipped_missing_partner=1), timeout_s=10, what="first frame handled")
        for i in range(1, 7):                                            # pairs (0,1) .. (5,6): one profile each
            send(i, images[i], i)
        before = list(camera.profiles)
        assert len(before) == 6
        # frame 6 is the first half of pair (6,7): the process dies holding it
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
        camera.diagnostics.clear()
        second = subprocess.Popen(args, env=ros_env, stderr=subprocess.PIPE, text=True)
        wait_for(lambda: camera.pipeline_subscribers() - dead and diag_with(frames=0)(), timeout_s=30,
                 what="restarted pipeline up")
        time.sleep(0.5)                                                  # let the new subscription match
        # frame 7 went to the dead process; the restarted one gets the pass again from frame 8 on,
        # the same images as frames 0..5 (light 8 % 2 = 0 like frame 0)
        camera.frame_pub.publish(frame_message(images[0], 8))
        wait_for(diag_with(frames=1, skipped_missing_partner=1, pairs=0, profiles_published=0), timeout_s=10,
                 what="restarted pipeline's first frame skipped as missing partner")
        last_skip = [d["last_skip"] for d in camera.diagnostics if d.get("frames") == "1"][-1]
        assert last_skip.startswith("frame_index 8 missing_partner") and "frame_index 7" in last_skip
        assert len(camera.profiles) == 6                                 # nothing from the half pair
        for i in range(1, 6):
            send(8 + i, images[i], 6 + i)
        time.sleep(1.5)                                                  # no late or extra publication
        after = camera.profiles[6:]
        assert len(after) == 5
        wait_for(diag_with(frames=6, pairs=5, profiles_published=5, skipped=1, skipped_missing_partner=1),
                 timeout_s=5, what="restarted pipeline's counters")
        for a, b in zip(before[:5], after):                               # the same pairs measure the same
            assert a.source == b.source == SurfaceProfile.SOURCE_MEASURED and not b.normalised
            assert len(b.heights) > 32 and np.all(np.isfinite(b.heights))
            assert b.start_position_mm == a.start_position_mm and b.sample_spacing_mm == a.sample_spacing_mm
            np.testing.assert_allclose(b.heights, a.heights, rtol=0, atol=1e-9)
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)
