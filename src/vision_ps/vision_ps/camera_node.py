"""dps_camera: PhotometricFrame on /camera/frame, triggered at feed-encoder positions (thesis 4.6.1).

A thin shell over ``frame_sources`` (parameter ``source``: ``sim`` (default), ``device`` or ``folder``):
it declares the parameters and checks them (``camera_params``), passes FeedSamples (and, for ``sim``, the
latched ground-truth SurfaceProfiles) to the source, polls ``device``/``folder`` sources at ``fps``, stamps
and publishes the frames the source gives and reports its counters on /diagnostics.  A ``sim`` frame is
stamped by interpolating the FeedSample stamps at its trigger count, a ``device`` frame with the latest
FeedSample's, a ``folder`` frame with the node's clock.  The node stops (``finished``) after ``max_frames``
frames or at the end of a file source.  ``cutterhead_offset_mm``: the camera axis downstream of the
cutterhead axis (dps_pipeline's parameter of the same name).

Standard topics: each frame's image, the same sensor_msgs/Image as in its PhotometricFrame (mono8, or mono16
with 12-bit data in the low bits; header.stamp = the frame's plant time, frame_id ``camera_optical``), also on
/camera/image_raw, with /camera/camera_info (the camera model, ``camera_info``: plumb_bob, K, D) under the same
header, for viewers and recorders; each is published only while it has a subscriber (a frame is megabytes).

Lifecycle (a managed node, rclpy.lifecycle): unconfigured -> configure (parameters read and checked, the frame
source built) -> inactive -> activate -> active (frames published) -> deactivate -> inactive -> cleanup ->
unconfigured.  Inactive, no frame is triggered or rendered; the ground truth is still buffered (the wood under
the camera is there whatever the camera does; what has passed the camera is forgotten), so frames resume at
activate without a gap, triggering afresh at the current feed position.  ``autostart`` (read-only, default
true) configures and activates in the constructor, where a bad parameter is still a ValueError (one line,
exit 2).

Camera set-up (sim): ``fps``, ``height_px`` (rows read out), ``exposure_s``, ``strobe_us``/``strobe_overdrive``,
``fov_mm`` and the sensor's frame-time model ``sensor_timing_us`` are checked at configure
(``camera_setup``: a rate the sensor cannot reach at that many rows is refused, naming its maximum; with
``feed_speed_mm_s`` > 0 a set-up that cannot take pairs at that speed is refused with the numbers) and at
each feed speed seen (WARN on /diagnostics with the frame spacing, common columns and blur).

Diagnostics: "dps_camera: camera" on /diagnostics at 1 Hz: the counters, the lifecycle state and the frames
per second over the report window against ``fps``, WARN beyond ``diagnostics.RATE_TOLERANCE`` for the polled
sources (device, folder); sim frames follow the feed encoder, so their rate is reported, not judged.
Inactive or unconfigured is OK, saying so (``camera_status.judge_camera``).
"""
from __future__ import annotations

import array
import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import CameraInfo, Image

from planer_msgs.msg import FeedSample, PhotometricFrame, SurfaceProfile
from planer_tools import contract
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from . import camera_sim as cs
from .camera_info import OPTICAL_FRAME, camera_info_fields
from .camera_params import CAMERA_PARAMETERS, check_camera_parameters
from .camera_status import judge_camera, trigger_time_s
from .frame_sources import make_frame_source


DIAGNOSTIC_TASK = "camera"   # status name "dps_camera: camera"


def _stamp(time_s: float) -> Time:
    sec = int(math.floor(time_s))
    return Time(sec=sec, nanosec=int(round((time_s - sec) * 1e9)) % 1_000_000_000)


def _seconds(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


def image_to_msg(image) -> Image:
    """mono8 (uint8) or mono16 (uint16, e.g. 12-bit data) sensor_msgs/Image, little endian."""
    img = np.ascontiguousarray(image)
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image: got shape {img.shape} {img.dtype}; expected a 2-D uint8 or uint16 array")
    img = img.astype(img.dtype.newbyteorder("<"), copy=False)
    msg = Image(height=img.shape[0], width=img.shape[1], encoding="mono8" if img.dtype.itemsize == 1 else "mono16",
                is_bigendian=0, step=img.shape[1] * img.dtype.itemsize)
    msg.data = array.array("B", img.tobytes())
    return msg


def frame_message(frame: cs.SimFrame, frame_index: int, stamp: Time | None = None,
                  frame_id: str = OPTICAL_FRAME) -> PhotometricFrame:
    """The PhotometricFrame of one simulated frame (no ROS traffic: usable from tests)."""
    msg = PhotometricFrame(image=image_to_msg(frame.image), frame_index=int(frame_index),
                           light_index=int(frame.light_index), light_azimuth_deg=float(frame.azimuth_deg),
                           light_zenith_deg=float(frame.zenith_deg), feed_encoder_count=int(frame.encoder_count),
                           exposure_s=float(frame.exposure_s), px_per_mm=float(frame.px_per_mm))
    if stamp is not None:
        msg.image.header.stamp = stamp
    msg.image.header.frame_id = frame_id
    return msg


def camera_info_message(camera: cs.CameraConfig, image: Image) -> CameraInfo:
    """The CameraInfo of ``camera`` for ``image`` (its size and header)."""
    f = camera_info_fields(camera, int(image.width), int(image.height))
    return CameraInfo(header=image.header, width=f["width"], height=f["height"],
                      distortion_model=f["distortion_model"], d=f["d"], k=f["k"], r=f["r"], p=f["p"])


class DpsCameraNode(ManagedCallbacks, LifecycleNode):
    frame_message = staticmethod(frame_message)

    def __init__(self, **kwargs):
        super().__init__("dps_camera", **kwargs)
        self.autostart = declare(self, "autostart", True, "configure and activate at start (false: start "
                                 "unconfigured: no frame source, no frames, until configured and activated)",
                                 read_only=True)
        self._declare_parameters()
        self.p = None                   # the parameters read at configure
        self.source = self.get_parameter("source").value
        self.frame_source = None        # built by configure, dropped by cleanup
        self._armed = False             # active: frames published
        self._config_subs, self._config_timers = [], []   # what needs the frame source (ground truth, polling)
        self.frames_published = 0
        self._first_frame_wall = None
        self._last_frame_wall = None
        self._feed = None               # latest FeedSample
        self._prev_feed = None

        self.pub = self.create_publisher(PhotometricFrame, contract.PHOTOMETRIC_FRAME, contract.SENSOR_FRAMES)
        self.image_pub = self.create_publisher(Image, contract.CAMERA_IMAGE, contract.SENSOR_FRAMES)
        self.info_pub = self.create_publisher(CameraInfo, contract.CAMERA_INFO, contract.SENSOR_FRAMES)
        self._diag_base = (time.monotonic(), 0)   # report window start: time, frames published
        self._feed_from = first_source_subscription(self, FeedSample, contract.FEED_SAMPLE, self._on_feed,
                                                    contract.CONTROL_STREAM)[1]          # one driver
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, self._hardware_id(), self._judge)
        self._autostart()

    # the source's state, read by tests and diagnostics (0 / False while unconfigured)
    finished = property(lambda self: self.frame_source is not None and self.frame_source.finished)
    unreadable = property(lambda self: self.frame_source.unreadable if self.frame_source else 0)
    triggers_out_of_view = property(lambda self: self.frame_source.triggers_out_of_view if self.frame_source else 0)
    ground_truth_profiles = property(lambda self: self.frame_source.ground_truth_profiles if self.frame_source
                                     else 0)
    track = property(lambda self: getattr(self.frame_source, "track", None))

    # --- lifecycle ---
    def _configure(self):
        """Parameters and the frame source (its ground-truth subscription and poll timer); raises ValueError."""
        p = self._read_parameters()
        source = make_frame_source(p, logger=self.get_logger())
        self.p, self.source, self.frame_source = p, p["source"], source
        self.diagnostics.hardware_id = self._hardware_id()
        self.frames_published = 0
        self._first_frame_wall = self._last_frame_wall = None
        if source.wants_ground_truth:
            self._config_subs.append(self.create_subscription(
                SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self._on_ground_truth, contract.GROUND_TRUTH_STREAM))
        if source.polled:
            self._config_timers.append(self.create_timer(1.0 / p["fps"], self._on_tick))
        self._diag_base = (time.monotonic(), 0)

    def _release_configuration(self):
        for sub in self._config_subs:
            self.destroy_subscription(sub)
        for timer in self._config_timers:
            self.destroy_timer(timer)
        self._config_subs, self._config_timers = [], []
        if self.frame_source is not None:
            self.frame_source.close()
        self.frame_source = None

    def _arm(self):
        """Activate: frames from the current feed position on, the rate window anew."""
        self.frame_source.resume()
        self._diag_base = (time.monotonic(), self.frames_published)

    def _state_label(self) -> str:
        if self._armed:
            return "active"
        return "inactive" if self.frame_source is not None else "unconfigured"

    # --- parameters ---
    def _declare_parameters(self) -> None:
        for name, (default, description, limits) in CAMERA_PARAMETERS.items():
            declare(self, name, default, description, read_only=True, **limits)   # read at configure
        self._parameter_names = tuple(CAMERA_PARAMETERS)

    def _read_parameters(self) -> dict:
        """The parameters' values, checked (``camera_params``); raises ValueError on a bad one."""
        return check_camera_parameters({name: self.get_parameter(name).value for name in self._parameter_names})

    # --- publishing ---
    def _publish_all(self, frames):
        for frame in frames:
            msg = frame_message(frame, self.frames_published, self._stamp_for(frame))
            self.pub.publish(msg)
            if self.image_pub.get_subscription_count():
                self.image_pub.publish(msg.image)
            if self.info_pub.get_subscription_count():
                self.info_pub.publish(camera_info_message(self.frame_source.camera, msg.image))
            self.frames_published += 1
            now = time.monotonic()
            if self._first_frame_wall is None:
                self._first_frame_wall = now
            self._last_frame_wall = now

    def _stamp_for(self, frame: cs.SimFrame) -> Time:
        rule = self.frame_source.stamp_by
        if rule == "trigger":
            return self._trigger_stamp(frame.encoder_count)
        if rule == "feed" and self._feed is not None:
            return self._feed.header.stamp
        return self.get_clock().now().to_msg()

    def _trigger_stamp(self, count: int) -> Time:
        a, b = self._prev_feed, self._feed
        if a is None or b.position_counts == a.position_counts:
            return b.header.stamp
        return _stamp(trigger_time_s(count, a.position_counts, _seconds(a.header.stamp), b.position_counts,
                                     _seconds(b.header.stamp)))

    def frame_rate_hz(self) -> float:
        """Mean rate of the frames published so far (wall clock)."""
        if self.frames_published < 2:
            return float("nan")
        return (self.frames_published - 1) / max(self._last_frame_wall - self._first_frame_wall, 1e-9)

    # --- inputs ---
    def _on_ground_truth(self, msg: SurfaceProfile):
        if msg.source != SurfaceProfile.SOURCE_GROUND_TRUTH or self.frame_source is None:
            return
        frames = self.frame_source.add_ground_truth(msg.start_position_mm, msg.sample_spacing_mm, msg.heights)
        if self._armed:
            self._publish_all(frames)      # inactive: buffered, the frames (lazy) never rendered

    def _on_feed(self, msg: FeedSample):
        self._prev_feed, self._feed = self._feed, msg
        if self.frame_source is None:
            return
        if self._armed:
            self._publish_all(self.frame_source.on_feed(msg.position_counts, msg.speed_mm_s, msg.mm_per_count))
        else:
            self.frame_source.idle(msg.position_counts, msg.speed_mm_s, msg.mm_per_count)

    def _on_tick(self):
        if self._armed:
            self._publish_all(self.frame_source.poll())

    # --- status ---
    def counters(self) -> dict:
        src = self.frame_source
        if src is None:
            return {"frames_published": self.frames_published}
        return {"frames_published": self.frames_published, **src.counters(),
                "frame_rate_hz": round(self.frame_rate_hz(), 2) if self.frames_published > 1 else 0.0,
                "render_ms_mean": round(1e3 * src.render_s / self.frames_published, 2)
                if self.frames_published and self.source == "sim" else 0.0}

    def _hardware_id(self) -> str:
        return f"dps-camera-{self.source}"

    def _judge(self, advance: bool = True):
        """The camera's status on /diagnostics (``camera_status.judge_camera``) over the report window."""
        now = time.monotonic()
        t0, frames0 = self._diag_base
        if advance:
            self._diag_base = (now, self.frames_published)
        rate_hz = (self.frames_published - frames0) / max(now - t0, 1e-6)
        return judge_camera(self.frame_source, self.counters(), state=self._state_label(), armed=self._armed,
                            source_name=self.source, expected_hz=float(self.p["fps"]) if self.p else float("nan"),
                            rate_hz=rate_hz, feed_problem=self._feed_from.problem)

    def destroy_node(self):
        self._armed = False
        self._release_configuration()
        return super().destroy_node()

def main(argv=None) -> int:
    return run_node(DpsCameraNode, argv)


if __name__ == "__main__":
    sys.exit(main())
