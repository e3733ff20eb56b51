"""dps_camera's standard topics over DDS: /camera/image_raw is each PhotometricFrame's image (same pixels, same
stamp), /camera/camera_info states the camera model (plumb_bob, K, D), and dps_pipeline's undistortion agrees
with it (OpenCV's cv2.undistortPoints on CameraInfo's K and D inverts the pipeline's maps)."""
import math

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image

from planer_msgs.msg import FeedSample, MachiningParameters, PhotometricFrame, SurfaceProfile
from planer_tools import contract
from vision_ps import camera_sim as cs
from vision_ps.camera_info import camera_info_fields, distortion_vector
from vision_ps.camera_node import DpsCameraNode
from vision_ps.pipeline_node import DpsPipelineNode, image_from_msg
import pytest

pytestmark = pytest.mark.graph

FEED_MM_S = 133.0
MM_PER_COUNT = 0.01
VIEW_MM = 100.0          # camera axis downstream of the cutterhead: frames see workpiece x = table - 126 .. - 74 mm
FRAMES = 4


class Listener(Node):
    def __init__(self, context):
        super().__init__("camera_topics_listener", context=context)
        self.gt_pub = self.create_publisher(SurfaceProfile, contract.GROUND_TRUTH_PROFILE,
                                            contract.GROUND_TRUTH_STREAM)
        self.feed_pub = self.create_publisher(FeedSample, contract.FEED_SAMPLE, contract.CONTROL_STREAM)
        self.frames, self.images, self.infos = [], [], []
        self.create_subscription(PhotometricFrame, contract.PHOTOMETRIC_FRAME, self.frames.append,
                                 contract.SENSOR_FRAMES)
        self.create_subscription(Image, contract.CAMERA_IMAGE, self.images.append, contract.SENSOR_FRAMES)
        self.create_subscription(CameraInfo, contract.CAMERA_INFO, self.infos.append, contract.SENSOR_FRAMES)


def _stamp(t_s: float) -> Time:
    sec = int(math.floor(t_s))
    return Time(sec=sec, nanosec=int(round((t_s - sec) * 1e9)) % 1_000_000_000)


def _key(stamp):
    return stamp.sec, stamp.nanosec


def test_image_raw_and_camera_info_match_the_frames_and_the_pipeline(ros_context, spin_nodes, wait_for):
    camera = DpsCameraNode(context=ros_context, parameter_overrides=[
        Parameter("cutterhead_offset_mm", value=VIEW_MM), Parameter("bits", value=12),
        Parameter("max_frames", value=FRAMES), Parameter("seed", value=5)])
    pipeline = DpsPipelineNode(context=ros_context, parameter_overrides=[
        Parameter("cutterhead_offset_mm", value=VIEW_MM)])
    listen = Listener(ros_context)
    spin_nodes(camera, pipeline, listen)
    wait_for(lambda: camera.image_pub.get_subscription_count() >= 1 and camera.info_pub.get_subscription_count() >= 1
             and camera.pub.get_subscription_count() >= 2 and listen.feed_pub.get_subscription_count() >= 2
             and listen.gt_pub.get_subscription_count() >= 1, timeout_s=30, what="discovery")

    x_mm = np.arange(0.0, 100.0, 0.005)
    heights_um = 3.0 * (1.0 + np.cos(2 * math.pi * x_mm / 2.0))        # cuttermarks at a 2 mm pitch
    listen.gt_pub.publish(SurfaceProfile(
        source=SurfaceProfile.SOURCE_GROUND_TRUTH, sample_spacing_mm=0.005, start_position_mm=0.0,
        heights=heights_um.tolist(), params=MachiningParameters(knife_count=4, knife_radii_mm=[60.0] * 4,
                                                                spindle_speed_rpm=1000.0, feed_speed_mm_s=FEED_MM_S)))
    wait_for(lambda: camera.ground_truth_profiles == 1, timeout_s=30, what="the ground truth at the camera")
    k = 0
    while camera.frames_published < FRAMES and k < 60:      # table 110 .. 190 mm, plant time 0 .. 0.6 s
        t_s = 0.01 * k
        pos_mm = 110.0 + FEED_MM_S * t_s
        listen.feed_pub.publish(FeedSample(stamp=_stamp(t_s), sample_index=10 * k,
                                           position_counts=int(round(pos_mm / MM_PER_COUNT)), position_mm=pos_mm,
                                           speed_mm_s=FEED_MM_S, mm_per_count=MM_PER_COUNT))
        wait_for(lambda: camera._feed is not None and camera._feed.sample_index == 10 * k, timeout_s=30,
                 what=f"feed sample {k} at the camera")
        k += 1
    wait_for(lambda: len(listen.frames) >= FRAMES and len(listen.images) >= FRAMES and len(listen.infos) >= FRAMES,
             timeout_s=60, what="frames, images and camera infos")

    # image_raw: the PhotometricFrame's image, pixel for pixel, under the same header
    frames = {_key(f.image.header.stamp): f for f in listen.frames}
    assert len(frames) == len(listen.frames)                 # one stamp per frame
    for img_msg in listen.images:
        frame = frames[_key(img_msg.header.stamp)]
        img, reason, _ = image_from_msg(img_msg)
        ref, _, _ = image_from_msg(frame.image)
        assert reason == "" and img_msg.encoding == "mono16" and img.shape == (964, 1292)
        assert np.array_equal(img, ref) and img_msg.header.frame_id == "camera_optical"
        assert 0 < int(img.max()) <= 4095                    # 12-bit data in the low bits of 16
        t_s = img_msg.header.stamp.sec + 1e-9 * img_msg.header.stamp.nanosec
        assert 0.0 < t_s < 0.6                                # plant time (the feed stamps), not wall time

    # camera_info: the camera model, the image's header
    model = cs.CameraConfig()
    k_model = model.camera_matrix
    assert k_model[0, 0] == cs.APPENDIX_A_FOCAL_PX[0] and k_model[0, 2] == (1292 - 1) / 2
    for info in listen.infos:
        assert _key(info.header.stamp) in frames and info.header.frame_id == "camera_optical"
        assert (info.width, info.height, info.distortion_model) == (1292, 964, "plumb_bob")
        assert np.array_equal(np.reshape(info.k, (3, 3)), k_model)
        assert list(info.d) == [cs.APPENDIX_A_K1, 0.0, 0.0, 0.0, 0.0]
        assert np.array_equal(np.reshape(info.r, (3, 3)), np.eye(3))
        assert np.array_equal(np.reshape(info.p, (3, 4)), np.hstack([k_model, np.zeros((3, 1))]))
    info = listen.infos[-1]
    k_info, d_info = np.reshape(info.k, (3, 3)), np.asarray(info.d)

    # the pipeline's lens model is CameraInfo's: same K, same D (its k1 parameter on normalised coordinates)
    rec = pipeline.core.reconstructor(listen.frames[-1].px_per_mm)
    assert np.array_equal(rec.camera_matrix, k_info) and np.array_equal(rec.config.dist_vector(), d_info)

    # Where the pipeline's remap reads each corrected pixel (its undistortion applied to coordinate ramps):
    # cv2.undistortPoints(K, D) of that source point gives the corrected pixel back.  The remap's maps are
    # fixed point (CV_16SC2, 1/32 px interpolation table): each source point is within 1/64 px, which the lens
    # (local scale <= 1.02) maps to <= 0.016 px, so 0.02 px, not 1e-6 (a k1 10 % off is 0.25 px).
    rows, cols = 964, 1292
    ramp_u = np.tile(np.arange(cols, dtype=np.float32), (rows, 1))
    ramp_v = np.tile(np.arange(rows, dtype=np.float32)[:, None], (1, cols))
    src_u, src_v = rec.undistorted(ramp_u), rec.undistorted(ramp_v)
    vv, uu = np.meshgrid(np.linspace(2, rows - 3, 9).astype(int), np.linspace(2, cols - 3, 13).astype(int),
                         indexing="ij")
    src = np.stack([src_u[vv, uu], src_v[vv, uu]], axis=-1).reshape(-1, 1, 2).astype(np.float64)
    back = cv2.undistortPoints(src, k_info, d_info, P=k_info).reshape(-1, 2)
    corrected = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64)
    moved = np.hypot(*(src.reshape(-1, 2) - corrected).T)
    assert moved.max() > 1.0                                  # the lens does move the corners (k1 < 0: inwards)
    assert np.abs(back - corrected).max() <= 0.02

    # The model itself, in float64: the pipeline's K and d projected by OpenCV, undone by CameraInfo's K, D.
    norm = cv2.undistortPoints(corrected.reshape(-1, 1, 2), rec.camera_matrix, np.zeros(5)).reshape(-1, 2)
    pts3 = np.hstack([norm, np.ones((norm.shape[0], 1))])
    distorted, _ = cv2.projectPoints(pts3, np.zeros(3), np.zeros(3), rec.camera_matrix, rec.config.dist_vector())
    back = cv2.undistortPoints(distorted, k_info, d_info, P=k_info).reshape(-1, 2)
    assert np.abs(back - corrected).max() < 1e-6


def test_camera_info_fields_state_the_model_and_refuse_what_plumb_bob_cannot_say():
    cam = cs.CameraConfig(width_px=640, height_px=480, dist_coeffs=(-0.1, 0.01, 0.001, -0.002))
    f = camera_info_fields(cam)
    assert f["d"] == [-0.1, 0.01, 0.001, -0.002, 0.0] and f["k"][2] == 319.5 and f["k"][5] == 239.5
    assert camera_info_fields(cam, 320, 240)["k"][2] == 159.5          # a device image of another size
    assert distortion_vector((-0.11749,)) == [-0.11749, 0.0, 0.0, 0.0, 0.0]
    try:
        distortion_vector((-0.1, 0, 0, 0, 0, 0.5, 0, 0))
    except ValueError as exc:
        assert "rational" in str(exc)
    else:
        raise AssertionError("rational coefficients accepted")
