"""dps_camera and dps_pipeline over DDS, launch-free: a simulated machine feeds ground truth, the
feed table and the spindle; the camera triggers frames on the feed encoder; the pipeline measures
the cuttermarks.  Invalid frames are skipped and counted.  planer-ps is installed and exits 2."""
import math
import subprocess
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Header
from rclpy.node import Node
from rclpy.parameter import Parameter

from planer_msgs.msg import (FeedSample, MachiningParameters, PhotometricFrame, SpindleSample, SurfaceProfile,
                             SurfaceQuality)
from planer_tools import contract
from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
from vision_ps import camera_sim as cs
from vision_ps.camera_node import DpsCameraNode, frame_message, image_to_msg
from vision_ps.pipeline_node import DpsPipelineNode, image_from_msg
from vision_ps.scene_track import SceneTrack

pytestmark = pytest.mark.graph

RADII = (60.0,) * 4
COUNTS = [60, 560, 1060, 1560]
RPM, FEED = 1000.0, 133.0          # 4 knives: pitch v / (N n) = 1.995 mm
PERIOD_S = 1e-3                     # spindle samples at 1 kHz, FeedSample every 10
MM_PER_COUNT = 0.01
VIEW_MM = 100.0                     # camera axis downstream of the cutterhead
ROWS = 128                          # short frames keep the test fast; full width 1292 px


def _params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def _ground_truth(revs=13):
    angles = [2 * math.pi * (c - COUNTS[0]) / 2000 for c in COUNTS]
    surf = simulate_surface(CuttingParams(RADII, FEED, RPM), revs=revs, knife_angles_rad=angles)
    x, h = resample_uniform(surf, 0.005)
    return surf, x, h


class Machine(Node):
    """The plant's side of the contract, scripted: ground-truth blocks, feed table and spindle on one
    clock.  ECAT's x = v t is the table position when that point was cut (knife 0 a quarter turn
    before its lowest point at t = 0), so spindle angle and table agree with the ground truth."""

    def __init__(self, context):
        super().__init__("machine_script", context=context)
        self.gt_pub = self.create_publisher(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, contract.LATCHED)
        self.feed_pub = self.create_publisher(FeedSample, contract.FEED_SAMPLE, contract.CONTROL_STREAM)
        self.spindle_pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.profiles, self.qualities, self.diagnostics = [], [], []
        self.create_subscription(SurfaceProfile, contract.MEASURED_PROFILE, self.profiles.append, contract.RESULTS)
        self.create_subscription(SurfaceQuality, contract.SURFACE_QUALITY, self.qualities.append, contract.RESULTS)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self.diagnostics.append, 10)

    def publish_block(self, x, h):
        params = MachiningParameters(knife_count=4, knife_radii_mm=list(RADII), spindle_speed_rpm=RPM,
                                     feed_speed_mm_s=FEED)
        self.gt_pub.publish(SurfaceProfile(source=SurfaceProfile.SOURCE_GROUND_TRUTH, sample_spacing_mm=0.005,
                                           start_position_mm=float(x[0]), heights=(h - h.min()).tolist(),
                                           params=params))

    def publish_sample(self, k):
        t = k * PERIOD_S
        angle = 2 * math.pi * COUNTS[0] / 2000 - math.pi / 2 + 2 * math.pi * RPM / 60 * t
        seen = angle >= 0
        wrapped = angle % (2 * math.pi)
        stamp = cs_stamp(t)
        self.spindle_pub.publish(SpindleSample(
            header=Header(stamp=stamp), sample_index=k, period_s=PERIOD_S,
            encoder_count=int(wrapped / (2 * math.pi) * 2000) % 2000,
            revolution=int(angle // (2 * math.pi)) + 1 if seen else 0, index_seen=seen,
            angle_rad=wrapped if seen else math.nan, spindle_speed_rpm=RPM))
        if k % 10 == 0:
            pos = FEED * t
            self.feed_pub.publish(FeedSample(header=Header(stamp=stamp), sample_index=k,
                                             position_counts=int(pos / MM_PER_COUNT),
                                             position_mm=pos, speed_mm_s=FEED, mm_per_count=MM_PER_COUNT))


def cs_stamp(t):
    from builtin_interfaces.msg import Time
    return Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000)


def _match(measured_x, true_x, tol_mm=0.3):
    idx = np.searchsorted(true_x, measured_x).clip(1, len(true_x) - 1)
    idx = np.where(np.abs(true_x[idx - 1] - measured_x) < np.abs(true_x[idx] - measured_x), idx - 1, idx)
    return idx, np.abs(true_x[idx] - measured_x) < tol_mm


def test_camera_and_pipeline_measure_the_ground_truth_marks(ros_context, spin_nodes, wait_for):
    surf, x, h = _ground_truth()
    camera = DpsCameraNode(context=ros_context, parameter_overrides=_params(
        height_px=ROWS, cutterhead_offset_mm=VIEW_MM, bits=12, seed=3, exposure_s=1e-3))
    pipe_common = dict(height_px=ROWS, cutterhead_offset_mm=VIEW_MM, profile_every_pairs=4)
    pipe = DpsPipelineNode(context=ros_context, parameter_overrides=_params(knife_radius_mm=60.0, **pipe_common))
    pipe_norm = DpsPipelineNode(context=ros_context, cli_args=["--ros-args", "-r", "__node:=dps_pipeline_normalised"],
                                parameter_overrides=_params(knife_radius_mm=0.0, **pipe_common))
    machine = Machine(ros_context)
    spin_nodes(camera)
    spin_nodes(pipe)
    spin_nodes(pipe_norm)
    spin_nodes(machine)
    wait_for(lambda: machine.gt_pub.get_subscription_count() >= 3 and machine.feed_pub.get_subscription_count() >= 3
             and machine.spindle_pub.get_subscription_count() >= 2
             and camera.pub.get_subscription_count() >= 2, timeout_s=10, what="discovery")

    # Ground truth in three blocks as the plant cuts it (each above its own deepest point,
    # adjacent blocks sharing the cusp between them): the camera stitches them.
    cuts = [0, len(x) // 3, 2 * len(x) // 3, len(x) - 1]
    for n, (a, b) in enumerate(zip(cuts, cuts[1:]), start=1):
        machine.publish_block(x[a:b + 1], h[a:b + 1])
        wait_for(lambda: camera.ground_truth_profiles == n, what=f"ground-truth block {n}")
    assert camera.track.resets == 0

    # The table runs from 0 to 166 mm at 133 mm/s (twice real time); frames start once the whole
    # field of view (52 mm, 100 mm downstream) is on cut wood, at table ~128 mm.
    t0 = time.monotonic()
    end = int(166.0 / FEED / PERIOD_S)
    for k in range(end + 1):
        machine.publish_sample(k)
        if k % 10 == 0:
            time.sleep(0.005)
    wait_for(lambda: len(machine.qualities) >= 2 and any(p.normalised for p in machine.profiles)
             and sum(not p.normalised for p in machine.profiles) >= 2, timeout_s=20, what="measured profiles")
    elapsed = time.monotonic() - t0
    assert camera.frames_published >= 9 and camera.triggers_out_of_view > 0
    assert pipe.counters()["skipped"] == 1 and pipe.skipped["missing_partner"] == 1  # the first frame only

    measured = [p for p in machine.profiles if not p.normalised]
    qualities = [q for q in machine.qualities if not q.heights_normalised]
    true = surf.marks
    for prof, q in zip(measured, qualities):
        assert prof.source == SurfaceProfile.SOURCE_MEASURED and prof.header.frame_id == "workpiece"
        assert prof.sample_spacing_mm == pytest.approx(52.0 / 1292)
        xs = prof.start_position_mm + prof.sample_spacing_mm * np.arange(len(prof.heights))
        truth = np.interp(xs, x, h)
        assert np.corrcoef(prof.heights, truth - np.polyval(np.polyfit(xs, truth, 1), xs))[0, 1] > 0.98
        assert prof.params.spindle_speed_rpm == RPM and prof.params.feed_speed_mm_s == FEED
        assert len(q.mark_x_mm) >= 20
        idx, ok = _match(np.asarray(q.mark_x_mm), true.x_mm)
        assert ok.all(), np.asarray(q.mark_x_mm)[~ok]
        width_err = np.asarray(q.mark_width_mm) - true.width_mm[idx]
        height_err = np.asarray(q.mark_height_um) / true.height_um[idx] - 1.0
        assert np.max(np.abs(width_err)) < 0.05, width_err
        assert np.max(np.abs(height_err)) < 0.10, height_err
        assert list(q.mark_knife) == list(true.knife[idx])
        assert list(q.mark_revolution) == list(true.revolution[idx])
        assert list(q.visible_knives) == [0, 1, 2, 3]
        assert q.desired_pitch_mm == pytest.approx(FEED / (4 * RPM / 60))
        assert 0 <= q.width_sd_mm < 0.05 and math.isfinite(q.width_sd_mm)
        assert 7.0 < q.rmax_um < 10.0  # ideal mark height 8.3 um
        print(f"\nthrough the nodes: {len(idx)} marks, width error max {np.max(np.abs(width_err)) * 1e3:.1f} um, "
              f"height error max {100 * np.max(np.abs(height_err)):.1f} %, width SD {q.width_sd_mm * 1e3:.1f} um; "
              f"camera {camera.counters()}; run {elapsed:.1f} s")

    norm = [p for p in machine.profiles if p.normalised]
    assert norm and all(min(p.heights) >= -1.0 and max(p.heights) <= 1.0 for p in norm)
    assert any(q.heights_normalised and math.isnan(q.rmax_um) for q in machine.qualities)
    # Every profile the normalising pipeline published arrives (it may still be finishing the last one).
    wait_for(lambda: pipe_norm.counters()["profiles_published"] == sum(p.normalised for p in machine.profiles),
             timeout_s=10, what="every normalised profile delivered")


def _frames(rows=64):
    """Valid simulated frames (light 0 and 1) and the trigger step between them."""
    surf, x, h = _ground_truth(revs=9)
    cam = cs.CameraConfig(height_px=rows)
    sim = cs.CameraSim(cs.make_scene(x, h, camera=cam, seed=5), cam, seed=6)
    count = int(x.mean() / cam.mm_per_count)
    step = cs.trigger_step_counts(FEED, cam)
    return sim, count, step, cam


def test_invalid_frames_are_skipped_counted_and_reported(ros_context, spin_nodes, wait_for):
    sim, count, step, cam = _frames()
    pipe = DpsPipelineNode(context=ros_context, parameter_overrides=_params(
        height_px=64, px_per_count=cam.px_per_count, knife_radius_mm=60.0))
    source = Machine(ros_context)
    frame_pub = source.create_publisher(PhotometricFrame, contract.PHOTOMETRIC_FRAME, contract.SENSOR_FRAMES)
    spin_nodes(pipe)
    spin_nodes(source)
    wait_for(lambda: frame_pub.get_subscription_count() > 0, what="pipeline subscription")

    def good(index, light, at):
        return frame_message(sim.frame(at, light), index)

    def send(msg):
        n = pipe.frames
        frame_pub.publish(msg)
        wait_for(lambda: pipe.frames == n + 1, what=f"frame {msg.frame_index} received")

    wrong_size = frame_message(cs.CameraSim(sim.scene, cs.CameraConfig(height_px=80), seed=1).frame(count, 0), 0)
    send(wrong_size)
    wrong_type = good(10, 0, count)
    wrong_type.image.encoding = "32FC1"
    send(wrong_type)
    send(good(20, 0, count))                       # nobody before it: missing partner
    send(good(30, 0, count))                       # missing partner ...
    send(good(31, 1, count - step))                # ... and the encoder went backwards
    send(good(40, 0, count))                       # missing partner ...
    saturated = good(41, 1, count + step)
    saturated.image = image_to_msg(np.full((64, 1292), 255, np.uint8))
    send(saturated)                                # ... and a saturated partner
    corrupt = good(50, 1, count + 2 * step)
    corrupt.image.data = corrupt.image.data[:-100]
    send(corrupt)

    want = {"wrong_size": 1, "wrong_type": 1, "missing_partner": 3, "encoder_backwards": 1, "saturated": 1,
            "corrupt_data": 1}
    got = {r: n for r, n in pipe.skipped.items() if n}
    assert got == want
    c = pipe.counters()
    assert c["frames"] == 8 and c["pairs"] == 0 and c["profiles_published"] == 0
    assert all(c[f"skipped_{r}"] == n for r, n in want.items())

    def reported():
        for d in source.diagnostics:
            for s in d.status:
                values = {kv.key: kv.value for kv in s.values}
                if s.name == "dps_pipeline: pipeline" and values.get("frames") == "8":
                    return s
        return None
    wait_for(lambda: reported() is not None, timeout_s=3, what="pipeline diagnostics")
    status = reported()
    values = {kv.key: kv.value for kv in status.values}
    assert status.level in (status.WARN, status.ERROR), status.message
    assert status.hardware_id and int(values["frames_lost"]) > 0      # frame_index 0, 10, 20, ...
    for reason, n in want.items():
        assert values[f"skipped_{reason}"] == str(n)
    time.sleep(0.2)
    assert source.profiles == [] and source.qualities == []  # nothing published from them

    # A valid pair after all that is measured (the node is not stuck).
    send(good(60, 0, count))
    send(good(61, 1, count + step))
    assert pipe.pairs == 1


def test_folder_source_three_lights_pairs_and_albedo(ros_context, spin_nodes, wait_for, tmp_path):
    """Folder mode: images + encoder CSV, lights 0, 1, 2 cycled; the pipeline pairs lights 0/1 and
    takes the composite-albedo spread (section 4.5) of every three consecutive frames."""
    import cv2
    sim, count, step, cam = _frames()
    rows = ["file,encoder_count,light_index"]
    for k in range(5):
        f = sim.frame(count + k * step, k % 3)
        cv2.imwrite(str(tmp_path / f"f{k}.png"), f.image)
        rows.append(f"f{k}.png,{f.encoder_count},{f.light_index}")
    rows.append("missing.png,1,0")
    (tmp_path / "encoders.csv").write_text("\n".join(rows) + "\n")
    camera = DpsCameraNode(context=ros_context, parameter_overrides=_params(
        source="folder", folder=str(tmp_path), height_px=64, fps=50.0))
    pipe = DpsPipelineNode(context=ros_context, parameter_overrides=_params(
        height_px=64, px_per_count=cam.px_per_count, knife_radius_mm=60.0, profile_every_pairs=2))
    sink = Machine(ros_context)
    spin_nodes(pipe, sink)
    wait_for(lambda: camera.pub.get_subscription_count() > 0, what="discovery")
    spin_nodes(camera)
    wait_for(lambda: camera.finished and pipe.frames == 5, what="folder frames")
    assert camera.unreadable == 1
    assert pipe.pairs == 2 and pipe.albedo_triplets == 3  # (0,1) twice; (0,1,2) (1,2,0) (2,0,1)
    assert pipe.albedo_sd == pytest.approx(sim.scene.albedo.target_sd, rel=0.25)
    wait_for(lambda: len(sink.profiles) == 1, what="profile of the two pairs")
    assert not sink.profiles[0].normalised


def test_device_source_reads_a_video_file_in_order_with_the_latest_feed_count(ros_context, spin_nodes, wait_for,
                                                                               tmp_path):
    """Device mode through OpenCV VideoCapture (here a lossless FFV1 file; a camera index or URL takes
    the same path): frames published in file order, lights by frame order, the encoder count the
    latest FeedSample (software latched), pixels as written, and the node finishes at the end."""
    import cv2
    sim, count, step, cam = _frames()
    images = [sim.frame(count + k * step, k % 2).image for k in range(4)]
    video = tmp_path / "run.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, images[0].shape[::-1], isColor=False)
    assert writer.isOpened()
    for img in images:
        writer.write(img)
    writer.release()
    got = []
    machine = Machine(ros_context)
    machine.create_subscription(PhotometricFrame, contract.PHOTOMETRIC_FRAME, got.append, contract.SENSOR_FRAMES)
    camera = DpsCameraNode(context=ros_context, parameter_overrides=_params(
        source="device", device=str(video), height_px=images[0].shape[0], fps=40.0))
    spin_nodes(machine)
    wait_for(lambda: camera.pub.get_subscription_count() > 0 and machine.feed_pub.get_subscription_count() > 0,
             what="discovery")
    machine.feed_pub.publish(FeedSample(position_counts=4321, position_mm=43.21, speed_mm_s=0.0, mm_per_count=0.01))
    spin_nodes(camera)   # its frame timer starts now, with the FeedSample already queued
    wait_for(lambda: camera.finished, what="end of the video file")
    wait_for(lambda: len(got) == camera.frames_published, what="every frame delivered")
    assert camera.frames_published == 4 and [f.light_index for f in got] == [0, 1, 0, 1]
    decoded = [image_from_msg(f.image)[0] for f in got]
    assert all(np.array_equal(d, img) for d, img in zip(decoded, images))
    assert {f.feed_encoder_count for f in got[1:]} == {4321}   # the first may precede the FeedSample


def test_image_conversion_round_trip_without_ros_traffic():
    sim, count, _, _ = _frames(rows=32)
    msg = frame_message(sim.frame(count, 1), 7)
    assert (msg.image.encoding, msg.image.step, msg.image.is_bigendian) == ("mono8", 1292, 0)
    assert msg.frame_index == 7 and msg.light_index == 1 and msg.light_azimuth_deg == 180.0
    img16 = (np.arange(32 * 1292, dtype=np.uint32) % 4096).astype(np.uint16).reshape(32, 1292)
    m16 = image_to_msg(img16)
    assert (m16.encoding, m16.step) == ("mono16", 2 * 1292)
    back, reason, _ = image_from_msg(m16)
    assert reason == "" and back.dtype == np.uint16 and np.array_equal(back, img16)
    m16.is_bigendian, m16.data = 1, bytes(img16.astype(">u2").tobytes())  # a big-endian driver
    assert np.array_equal(image_from_msg(m16)[0], img16)
    padded = image_to_msg(img16[:, :1290].copy())
    padded.step, padded.data = 2 * 1292, m16.data  # 4 bytes of row padding
    assert image_from_msg(padded)[0].shape == (32, 1290)


def test_scene_track_keeps_the_wood_when_the_scene_is_rebuilt():
    """Both frames of a pair must see the same albedo: chunks are fixed on the workpiece."""
    _, x, h = _ground_truth(revs=16)
    cam = cs.CameraConfig(height_px=32)
    track = SceneTrack(cam, seed=2, chunk_mm=40.0)
    half = len(x) // 2
    track.add_profile(x[0], 0.005, h[:half + 1])
    track.add_profile(x[half], 0.005, h[half:] + 5.0)  # another block, its own height origin
    assert track.coverage_mm == pytest.approx((x[0], x[-1]))
    a = track.scene_for(20.0, 30.0)      # built for [19.5, 50]
    b = track.scene_for(45.0, 55.0)      # beyond it: rebuilt
    assert a is not b and track.scene_for(46.0, 50.0) is b
    u = np.arange(45.0, 49.0, 0.25)
    col = lambda sc: np.round((u - sc.albedo.u0_mm) / sc.albedo.du_mm).astype(int)  # noqa: E731
    assert np.array_equal(a.albedo.values[:, col(a)], b.albedo.values[:, col(b)])
    xs = np.linspace(20.0, 75.0, 500)
    fine = lambda sc: np.interp(xs, sc.x0_mm + sc.dx_mm * np.arange(sc.height_um.size), sc.height_um)  # noqa: E731
    both = (xs >= 45.0) & (xs <= 50.0)
    assert np.allclose(fine(a)[both], fine(b)[both], rtol=0, atol=1e-9)
    truth = np.interp(xs, x, h)
    assert np.ptp(np.where(xs <= 50.0, fine(a), fine(b)) - truth) < 0.5  # the 5 um block offset is undone


def _run(args, env):
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("args", [
    ["planer-ps", "--image1", "/nonexistent/a.png", "--image2", "/nonexistent/b.png", "--px-per-mm", "24.85",
     "--shift-px", "10"],
    ["dps_camera", "--ros-args", "-p", "source:=bogus"],
    ["dps_pipeline", "--ros-args", "-p", "profile_every_pairs:=0"],
])
def test_installed_executables_refuse_bad_input_in_one_line(ros_env, args):
    out = _run(args, ros_env)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert ("source" in lines[0] or "profile_every_pairs" in lines[0] or lines[0].startswith("planer-ps:"))
