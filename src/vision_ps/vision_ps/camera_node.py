"""dps_camera: PhotometricFrame on /camera/frame, triggered at feed-encoder positions (thesis 4.6.1).

A thin shell over ``frame_sources`` (parameter ``source``: ``sim`` (default), ``device`` or ``folder``):
it declares and checks the parameters, passes FeedSamples (and, for ``sim``, the latched ground-truth
SurfaceProfiles) to the source, polls ``device``/``folder`` sources at ``fps``, stamps and publishes the
frames the source gives and reports its counters on /diagnostics.  A ``sim`` frame is stamped by
interpolating the FeedSample stamps at its trigger count, a ``device`` frame with the latest FeedSample's,
a ``folder`` frame with the node's clock.  The node stops (``finished``) after ``max_frames`` frames or at
the end of a file source.  ``cutterhead_offset_mm``: the camera axis downstream of the cutterhead axis
(dps_pipeline's parameter of the same name).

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
Inactive or unconfigured is OK, saying so.
"""
from __future__ import annotations

import array
import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.lifecycle import LifecycleNode
from sensor_msgs.msg import CameraInfo, Image

from planer_msgs.msg import FeedSample, PhotometricFrame, SurfaceProfile
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from . import camera_sim as cs
from .albedo import SPECIES
from .camera_info import OPTICAL_FRAME, camera_info_fields
from .frame_sources import GUPPY_TIMING_US, SOURCES, make_frame_source
from .lighting import AZIMUTHS_DEG, ZENITH_DEG, ps_azimuths_problem
from .near_light import LightGeometry, parse_light_positions


DIAGNOSTICS_PERIOD_S = 1.0   # /diagnostics report period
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
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self._diag_name = diag.status_name(self.get_name(), DIAGNOSTIC_TASK)
        self._diag_base = (time.monotonic(), 0)   # report window start: time, frames published
        self.create_subscription(FeedSample, contract.FEED_SAMPLE, self._on_feed, contract.CONTROL_STREAM)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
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
        # Every parameter is read at configure, when the frame source is made: read-only, so that a set at run
        # time is refused ("read-only") rather than accepted and ignored.
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        p = {
            "source": d("source", "sim", "'sim' (camera simulation), 'device' (OpenCV VideoCapture) or 'folder'"),
            "device": d("device", "0", "device mode: VideoCapture index, URL or video file"),
            "folder": d("folder", "", "folder mode: directory of the images"),
            "encoder_csv": d("encoder_csv", "encoders.csv",
                             "folder mode: CSV file,encoder_count,light_index (relative to folder)"),
            "fps": d("fps", 30.0, "device/folder mode: frame rate [Hz]; sim: camera frame rate for triggering"),
            "species": d("species", "beech", f"sim: wood species ({', '.join(SPECIES)})"),
            "exposure_s": d("exposure_s", 1e-3, "exposure time [s], 35e-6..1 (Appendix E: 35 us and up)",
                            float_range=(35e-6, 1.0)),
            "strobe_us": d("strobe_us", 0.0, "sim: light pulse inside the exposure [us] (0: light on through the "
                           "exposure); blur and signal follow the pulse", float_range=(0.0, 1e6)),
            "strobe_overdrive": d("strobe_overdrive", 1.0, "sim: strobe peak light over the continuous light, 1..100",
                                  float_range=(1.0, 100.0)),
            "feed_speed_mm_s": d("feed_speed_mm_s", 0.0, "sim: feed speed the set-up must take pairs at, checked at "
                                 "configure (0: checked at each feed speed seen, warning only)"),
            "mark_pitch_mm": d("mark_pitch_mm", 2.0, "sim: mark pitch the motion blur is judged against (blur <= "
                               "10 % of it)", float_range=(0.05, 100.0)),
            "sensor_timing_us": d("sensor_timing_us", list(GUPPY_TIMING_US), "sim: frame time model T = overhead + "
                                  "rows x line + (lines - rows) x dump, as [overhead_us, line_us, dump_line_us, "
                                  "lines clocked] (default: the Guppy PRO F-125's)"),
            "gain_db": d("gain_db", 0.0, "sim: camera gain [dB], 0..24.4 (Appendix E)", float_range=(0.0, 24.4)),
            "bits": d("bits", 8, "ADC bits: 8 (mono8) or 12 (12-bit data in mono16)"),
            "seed": d("seed", 0, "sim: noise and wood texture seed, >= 0"),
            "lights": d("lights", 2, "lights cycled per trigger: 2 (PS pair) or 3 (third light for albedo)",
                        int_range=(2, 3)),
            "zenith_deg": d("zenith_deg", ZENITH_DEG, "light zenith angle [deg]"),
            "azimuths_deg": d("azimuths_deg", list(AZIMUTHS_DEG), "light azimuths from image +x [deg], per light"),
            "light_positions_mm": d("light_positions_mm", "collimated", "sim: 'collimated' or each light's x,y,z [mm] "
                                    "in the camera frame on the surface, ';' between (near_light)"),
            "led_falloff_exponent": d("led_falloff_exponent", 0.0, "sim, with light_positions_mm: the LEDs' fall-off "
                                      "m of cos^m about their axis (aimed at the field centre), 0..50",
                                      float_range=(0.0, 50.0)),
            "cutterhead_offset_mm": d("cutterhead_offset_mm", 100.0,
                                      "sim: table travel from the cutterhead axis to the camera axis "
                                      "(downstream) [mm], as dps_pipeline's"),
            "width_px": d("width_px", 1292, "image width [px] (columns along the feed), 16..8192",
                          int_range=(16, 8192)),
            "height_px": d("height_px", 964, "image height [px], 16..8192", int_range=(16, 8192)),
            "fov_mm": d("fov_mm", cs.APPENDIX_A_FOV_MM, "field of view along the columns [mm] (px/mm = width/fov)"),
            "trigger_step_counts": d("trigger_step_counts", 0,
                                     "sim: encoder counts between triggers (0 = fewest for the frame rate)"),
            "max_frames": d("max_frames", 0, "stop after this many frames (0 = unlimited)"),
        }
        self._parameter_names = tuple(p)

    def _read_parameters(self) -> dict:
        """The parameters' values, checked; raises ValueError on a bad one."""
        p = {name: self.get_parameter(name).value for name in self._parameter_names}
        if p["source"] not in SOURCES:
            raise ValueError(f"parameter source = {p['source']!r}: expected one of {SOURCES}")
        if p["species"].lower() not in SPECIES:
            raise ValueError(f"parameter species = {p['species']!r}: expected one of {tuple(SPECIES)}")
        if p["bits"] not in (8, 12):
            raise ValueError(f"parameter bits = {p['bits']}: expected 8 or 12")
        if len(p["azimuths_deg"]) < p["lights"]:
            raise ValueError(f"parameter azimuths_deg has {len(p['azimuths_deg'])} entries: expected one per "
                             f"light ({p['lights']})")
        if not 0 < p["zenith_deg"] < 90:
            raise ValueError(f"parameter zenith_deg = {p['zenith_deg']}: expected 0 < zenith < 90 deg")
        if problem := ps_azimuths_problem(p["azimuths_deg"]):
            raise ValueError(f"parameter azimuths_deg = {problem}")
        positions = parse_light_positions(p["light_positions_mm"], p["lights"], "parameter light_positions_mm")
        if problem := LightGeometry(p["zenith_deg"], tuple(p["azimuths_deg"]), positions).problem():
            raise ValueError(f"parameter light_positions_mm: {problem}")
        p["light_positions"] = positions
        for name, most in (("fps", 1000.0), ("fov_mm", 2000.0), ("cutterhead_offset_mm", 5000.0)):
            if not (math.isfinite(p[name]) and 0 < p[name] <= most):
                raise ValueError(f"parameter {name} = {p[name]}: expected 0 < value <= {most:g}")
        if not (math.isfinite(p["feed_speed_mm_s"]) and 0 <= p["feed_speed_mm_s"] <= 10000):
            raise ValueError(f"parameter feed_speed_mm_s = {p['feed_speed_mm_s']}: expected 0..10000 (0: not checked "
                             "at configure)")
        for name in ("max_frames", "trigger_step_counts", "seed"):
            if p[name] < 0:
                raise ValueError(f"parameter {name} = {p[name]}: expected >= 0")
        half_view = p["fov_mm"] / 2.0
        if p["source"] == "sim" and not p["cutterhead_offset_mm"] > half_view:
            raise ValueError(f"parameter cutterhead_offset_mm = {p['cutterhead_offset_mm']}: expected > "
                             f"{half_view:g} mm "
                             "(half the field of view: the camera must look at cut surface only)")
        return p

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
            return self._feed.stamp
        return self.get_clock().now().to_msg()

    def _trigger_stamp(self, count: int) -> Time:
        a, b = self._prev_feed, self._feed
        if a is None or b.position_counts == a.position_counts:
            return b.stamp
        ta, tb = _seconds(a.stamp), _seconds(b.stamp)
        f = (count - a.position_counts) / (b.position_counts - a.position_counts)
        return _stamp(ta + min(max(f, 0.0), 1.0) * (tb - ta))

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

    def _publish_diagnostics(self):
        """The camera's status on /diagnostics: counters, lifecycle state, frames per second over the report
        window against ``fps`` (judged for polled sources only: sim frames follow the feed encoder)."""
        now = time.monotonic()
        t0, frames0 = self._diag_base
        self._diag_base = (now, self.frames_published)
        c = self.counters()
        state = self._state_label()
        if self.frame_source is None:
            self._send_status(diag.OK, "unconfigured (lifecycle): no frame source, no frames",
                              diag.key_values({"lifecycle_state": state, **c}))
            return
        rate_hz = (self.frames_published - frames0) / max(now - t0, 1e-6)
        expected_hz = float(self.p["fps"])
        judged = self._armed and self.frame_source.polled and not self.finished
        rate = {"lifecycle_state": state, "window_frame_rate_hz": rate_hz, "expected_rate_hz": expected_hz,
                "rate_checked": judged}
        values = [(k, str(v)) for k, v in c.items()] + diag.key_values(rate)
        message = (f"{c['frames_published']} frames ({self.source}), {c['frame_rate_hz']} fps, "
                   f"{c['triggers_out_of_view']} triggers out of view, {c['unreadable']} unreadable")
        if not self._armed:
            self._send_status(diag.OK, f"inactive (lifecycle): no frames; {message}", values)
            return
        check = getattr(self.frame_source, "setup_check", None)
        level = diag.worst(diag.WARN if c["unreadable"] or (check is not None and not check.ok) else diag.OK,
                           diag.rate_level(rate_hz, expected_hz, judged))
        if check is not None and not check.ok:
            message = f"camera set-up cannot take pairs at {check.speed_mm_s:g} mm/s ({check.problems[0]}); " + message
        if judged and diag.rate_problem(rate_hz, expected_hz) is not None:
            message = f"frame rate {rate_hz:.1f} fps, expected {expected_hz:g} fps; " + message
        self._send_status(level, message, values)

    def _send_status(self, level: int, message: str, values: list):
        status = DiagnosticStatus(level=bytes([level]), name=self._diag_name, hardware_id=f"dps-camera-{self.source}",
                                  message=message, values=[KeyValue(key=k, value=v) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def destroy_node(self):
        self._armed = False
        self._release_configuration()
        return super().destroy_node()

def main(argv=None) -> int:
    return run_node(DpsCameraNode, argv)


if __name__ == "__main__":
    sys.exit(main())
