"""Ten seconds of the simulated graph (plant, controller, camera) recorded with ``planer-record --all``, read
back by an independent reader (``mcap`` with ``mcap_ros2``'s decoder, from the definitions in the bag):
every topic there, the samples complete, and the camera's images the frames it sent."""
import subprocess
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_bringup import machine_config as mc
from planer_msgs.msg import PhotometricFrame
from planer_tools import contract
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode
from vision_ps.camera_node import DpsCameraNode
import pytest

pytestmark = pytest.mark.graph

TOPIC = contract.absolute_names()   # as the graph and the bag name them

SAMPLES = 10_000                          # 10 s of plant time at 1 kHz, paced at real time


class FrameTap(Node):
    """What the camera sent, as a subscriber on the graph receives it."""

    def __init__(self, context):
        super().__init__("frame_tap", context=context)
        self.frames = []
        self.create_subscription(PhotometricFrame, TOPIC.PHOTOMETRIC_FRAME, self.frames.append,
                                 contract.with_depth(contract.SENSOR_FRAMES, 500))


def _machine(**params):
    files = ["--ros-args", "--params-file", mc.config_file(mc.TABLE_8_7_MACHINE),
             "--params-file", mc.config_file(mc.CAMERA)]
    return {"cli_args": files, "parameter_overrides": [Parameter(k, value=v) for k, v in params.items()]}


def test_ten_seconds_of_the_graph_are_in_the_bag_as_they_were_published(ros_context, spin_nodes, wait_for,
                                                                          tmp_path, ros_env):
    out = tmp_path / "run"
    plant = SpindlePlantNode(context=ros_context, **_machine(max_samples=SAMPLES, lockstep_max_speed=1.0,
                                                             rpm=1000.0, feed_speed_mm_s=133.0))
    camera = DpsCameraNode(context=ros_context, **_machine(height_px=48, width_px=320, fps=11.0, bits=12))
    tap = FrameTap(ros_context)
    topics = [TOPIC.SPINDLE_SAMPLE, TOPIC.ACTUATOR_COMMAND, TOPIC.FEED_SAMPLE, TOPIC.CLOCK,
              TOPIC.GROUND_TRUTH_PROFILE, TOPIC.PHOTOMETRIC_FRAME, TOPIC.CAMERA_IMAGE, TOPIC.CAMERA_INFO,
              TOPIC.DIAGNOSTICS, "/rosout"]
    recorder = subprocess.Popen([sys.executable, "-m", "planer_tools.record_cli", str(out), "--all", "--count",
                                 str(SAMPLES), "--duration", "240"], env=ros_env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        def subscribed():
            return all(any(i.node_name == "planer_record" for i in tap.get_subscriptions_info_by_topic(t))
                       for t in topics if t not in (TOPIC.ACTUATOR_COMMAND,))
        wait_for(subscribed, timeout_s=90, what="planer-record subscribed to the graph's topics")
        spin_nodes(plant, ZeroControllerNode(context=ros_context), camera, tap)
        stdout, stderr = recorder.communicate(timeout=300)
    finally:
        recorder.kill()
    assert recorder.returncode == 0, stderr
    assert plant.finished and plant.samples_published == SAMPLES
    assert "0 gaps, 0 missing" in stdout, stdout

    (path,) = out.glob("*.mcap")
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        recorded = {}
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            recorded.setdefault(channel.topic, []).append(msg)
    assert set(topics) <= set(recorded), sorted(set(topics) - set(recorded))
    assert [m.sample_index for m in recorded[TOPIC.SPINDLE_SAMPLE]] == list(range(SAMPLES))
    clock = [m.clock.sec + 1e-9 * m.clock.nanosec for m in recorded[TOPIC.CLOCK]]
    assert clock == sorted(clock) and abs(clock[-1] - (SAMPLES - 1) * 1e-3) < 1e-9        # plant time

    sent = {(f.image.header.stamp.sec, f.image.header.stamp.nanosec): f for f in tap.frames}
    images = recorded[TOPIC.CAMERA_IMAGE]
    assert len(images) >= 50 and len(recorded[TOPIC.CAMERA_INFO]) == len(images)
    for image in images:                  # decodable to the frame the camera sent at the same instant
        frame = sent[(image.header.stamp.sec, image.header.stamp.nanosec)]
        assert (image.width, image.height, image.encoding) == (frame.image.width, frame.image.height, "mono16")
        assert image.header.frame_id == "camera_optical"
        pixels = np.frombuffer(bytes(image.data), "<u2").reshape(image.height, image.width)
        assert np.array_equal(pixels, np.frombuffer(bytes(frame.image.data), "<u2").reshape(pixels.shape))
        assert 0 < pixels.max() <= 4095                                                     # 12 bits in 16
