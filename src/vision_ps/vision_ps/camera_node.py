"""dps_camera: PhotometricFrame on /camera/frame, triggered at feed-encoder positions (thesis 4.6.1).

A thin shell over ``frame_sources`` (parameter ``source``: ``sim`` (default), ``device`` or ``folder``):
it declares and checks the parameters, passes FeedSamples (and, for ``sim``, the latched ground-truth
SurfaceProfiles) to the source, polls ``device``/``folder`` sources at ``fps``, stamps and publishes the
frames the source gives and reports its counters on /diagnostics.  A ``sim`` frame is stamped by
interpolating the FeedSample stamps at its trigger count, a ``device`` frame with the latest FeedSample's,
a ``folder`` frame with the node's clock.  The node stops (``finished``) after ``max_frames`` frames or at
the end of a file source.
"""
from __future__ import annotations

import array
import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import Image

from planer_msgs.msg import FeedSample, PhotometricFrame, SurfaceProfile
from planer_tools import contract
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from . import camera_sim as cs
from .albedo import SPECIES
from .frame_sources import SOURCES, make_frame_source
from .lighting import AZIMUTHS_DEG, ZENITH_DEG, ps_azimuths_problem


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
                  frame_id: str = "camera") -> PhotometricFrame:
    """The PhotometricFrame of one simulated frame (no ROS traffic: usable from tests)."""
    msg = PhotometricFrame(image=image_to_msg(frame.image), frame_index=int(frame_index),
                           light_index=int(frame.light_index), light_azimuth_deg=float(frame.azimuth_deg),
                           light_zenith_deg=float(frame.zenith_deg), feed_encoder_count=int(frame.encoder_count),
                           exposure_s=float(frame.exposure_s), px_per_mm=float(frame.px_per_mm))
    if stamp is not None:
        msg.image.header.stamp = stamp
    msg.image.header.frame_id = frame_id
    return msg


class DpsCameraNode(Node):
    frame_message = staticmethod(frame_message)

    def __init__(self, **kwargs):
        super().__init__("dps_camera", **kwargs)
        p = self._declare_parameters()
        self.p = p
        self.source = p["source"]
        self.frames_published = 0
        self._first_frame_wall = None
        self._last_frame_wall = None
        self._feed = None               # latest FeedSample
        self._prev_feed = None
        self.frame_source = None

        self.pub = self.create_publisher(PhotometricFrame, contract.PHOTOMETRIC_FRAME, contract.SENSOR_FRAMES)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.create_subscription(FeedSample, contract.FEED_SAMPLE, self._on_feed, contract.CONTROL_STREAM)
        self.frame_source = make_frame_source(p, logger=self.get_logger())
        if self.frame_source.wants_ground_truth:
            self.create_subscription(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self._on_ground_truth,
                                     contract.GROUND_TRUTH_STREAM)
        if self.frame_source.polled:
            self.create_timer(1.0 / p["fps"], self._on_tick)
        self.create_timer(1.0, self._publish_diagnostics)

    # the source's state, read by tests and diagnostics
    finished = property(lambda self: self.frame_source.finished)
    unreadable = property(lambda self: self.frame_source.unreadable)
    triggers_out_of_view = property(lambda self: self.frame_source.triggers_out_of_view)
    ground_truth_profiles = property(lambda self: self.frame_source.ground_truth_profiles)
    track = property(lambda self: getattr(self.frame_source, "track", None))

    # --- parameters ---
    def _declare_parameters(self) -> dict:
        # Every parameter is read once, when the frame source is made: read-only, so that a set at run time
        # is refused ("read-only") rather than accepted and ignored.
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
            "gain_db": d("gain_db", 0.0, "sim: camera gain [dB], 0..24.4 (Appendix E)", float_range=(0.0, 24.4)),
            "bits": d("bits", 8, "ADC bits: 8 (mono8) or 12 (12-bit data in mono16)"),
            "seed": d("seed", 0, "sim: noise and wood texture seed, >= 0"),
            "lights": d("lights", 2, "lights cycled per trigger: 2 (PS pair) or 3 (third light for albedo)",
                        int_range=(2, 3)),
            "zenith_deg": d("zenith_deg", ZENITH_DEG, "light zenith angle [deg]"),
            "azimuths_deg": d("azimuths_deg", list(AZIMUTHS_DEG), "light azimuths from image +x [deg], per light"),
            "view_offset_mm": d("view_offset_mm", 100.0,
                                "sim: table travel from the cutterhead axis to the camera axis [mm]"),
            "width_px": d("width_px", 1292, "image width [px] (columns along the feed), 16..8192",
                          int_range=(16, 8192)),
            "height_px": d("height_px", 964, "image height [px], 16..8192", int_range=(16, 8192)),
            "fov_mm": d("fov_mm", cs.APPENDIX_A_FOV_MM, "field of view along the columns [mm] (px/mm = width/fov)"),
            "trigger_step_counts": d("trigger_step_counts", 0,
                                     "sim: encoder counts between triggers (0 = fewest for the frame rate)"),
            "max_frames": d("max_frames", 0, "stop after this many frames (0 = unlimited)"),
        }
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
        for name, most in (("fps", 1000.0), ("fov_mm", 2000.0), ("view_offset_mm", 5000.0)):
            if not (math.isfinite(p[name]) and 0 < p[name] <= most):
                raise ValueError(f"parameter {name} = {p[name]}: expected 0 < value <= {most:g}")
        for name in ("max_frames", "trigger_step_counts", "seed"):
            if p[name] < 0:
                raise ValueError(f"parameter {name} = {p[name]}: expected >= 0")
        half_view = p["fov_mm"] / 2.0
        if p["source"] == "sim" and not p["view_offset_mm"] > half_view:
            raise ValueError(f"parameter view_offset_mm = {p['view_offset_mm']}: expected > {half_view:g} mm "
                             "(half the field of view: the camera must look at cut surface only)")
        return p

    # --- publishing ---
    def _publish_all(self, frames):
        for frame in frames:
            self.pub.publish(frame_message(frame, self.frames_published, self._stamp_for(frame)))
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
        if msg.source != SurfaceProfile.SOURCE_GROUND_TRUTH:
            return
        self._publish_all(self.frame_source.add_ground_truth(msg.start_position_mm, msg.sample_spacing_mm,
                                                             msg.heights))

    def _on_feed(self, msg: FeedSample):
        self._prev_feed, self._feed = self._feed, msg
        self._publish_all(self.frame_source.on_feed(msg.position_counts, msg.speed_mm_s, msg.mm_per_count))

    def _on_tick(self):
        self._publish_all(self.frame_source.poll())

    # --- status ---
    def counters(self) -> dict:
        return {"frames_published": self.frames_published, **self.frame_source.counters(),
                "frame_rate_hz": round(self.frame_rate_hz(), 2) if self.frames_published > 1 else 0.0,
                "render_ms_mean": round(1e3 * self.frame_source.render_s / self.frames_published, 2)
                if self.frames_published and self.source == "sim" else 0.0}

    def _publish_diagnostics(self):
        c = self.counters()
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if c["unreadable"] else DiagnosticStatus.OK,
            name="vision_ps: dps_camera", hardware_id=f"dps-camera-{self.source}",
            message=f"{c['frames_published']} frames ({self.source}), {c['frame_rate_hz']} fps, "
                    f"{c['triggers_out_of_view']} triggers out of view, {c['unreadable']} unreadable",
            values=[KeyValue(key=k, value=str(v)) for k, v in c.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def destroy_node(self):
        if self.frame_source is not None:
            self.frame_source.close()
        return super().destroy_node()


def main(argv=None) -> int:
    return run_node(DpsCameraNode, argv)


if __name__ == "__main__":
    sys.exit(main())
