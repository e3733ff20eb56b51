"""dps_camera: PhotometricFrame on /camera/frame, triggered at feed-encoder positions (thesis 4.6.1).

Sources (parameter ``source``)
- ``sim`` (default): the camera simulation (``camera_sim``) looking at the ground-truth surface.
  Ground-truth SurfaceProfiles (latched) are stitched by start_position_mm into a growing scene
  (``camera_sim.SceneTrack``); FeedSamples drive hardware triggering: one trigger every
  ``trigger_step_counts`` counts (default: the fewest counts that keep the frames a frame period
  apart at the current speed, ``camera_sim.trigger_step_counts``), lights alternating 0, 1 (, 2).
  A frame is the one triggered at that exact count (the card latches the encoder), so FeedSamples
  lost on the way delay frames but never misplace them.  Triggers whose field of view is not all
  on cut ground truth are skipped (workpiece not yet in view) or held until the cut arrives.
- ``device``: an OpenCV VideoCapture (camera index, URL or video file) read at ``fps``; light
  index by frame order, encoder count = the latest FeedSample (software latched, not exact).
- ``folder``: images listed in a CSV ``file,encoder_count,light_index`` published at ``fps``.
The node stops (``finished``) after ``max_frames`` frames or at the end of a file source.
"""
from __future__ import annotations

import array
import csv
import math
import os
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
from .lighting import AZIMUTHS_DEG, ZENITH_DEG, ps_azimuths_problem

SOURCES = ("sim", "device", "folder")
CSV_COLUMNS = ("file", "encoder_count", "light_index")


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
        self.lights = p["lights"]
        self.max_frames = p["max_frames"]
        self.camera = cs.CameraConfig(width_px=p["width_px"], height_px=p["height_px"], fov_mm=p["fov_mm"],
                                      bits=p["bits"])
        self.light_config = cs.LightConfig(zenith_deg=p["zenith_deg"], azimuths_deg=tuple(p["azimuths_deg"]))
        self.frames_published = 0
        self.finished = False
        self.triggers_out_of_view = 0   # field of view not all on cut surface: no frame
        self.unreadable = 0             # folder/device images that could not be read
        self.ground_truth_profiles = 0
        self.render_s = 0.0
        self._first_frame_wall = None
        self._last_frame_wall = None
        self._feed = None               # latest FeedSample
        self._prev_feed = None
        self.sim = None
        self.track = None
        self.next_trigger = None
        self._capture = None
        self._rows = []

        self.pub = self.create_publisher(PhotometricFrame, contract.PHOTOMETRIC_FRAME, contract.SENSOR_FRAMES)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.create_subscription(FeedSample, contract.FEED_SAMPLE, self._on_feed, contract.CONTROL_STREAM)
        if self.source == "sim":
            try:
                self.track = cs.SceneTrack(self.camera, lights=self.light_config, species=p["species"],
                                           exposure_s=p["exposure_s"], gain_db=p["gain_db"], seed=p["seed"])
            except cs.CameraSimError as exc:
                raise ValueError(f"camera simulation: {exc}") from None
            self.create_subscription(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self._on_ground_truth,
                                     contract.GROUND_TRUTH_STREAM)
        elif self.source == "device":
            self._open_device(p["device"])
            self.create_timer(1.0 / p["fps"], self._on_device_tick)
        else:
            self._rows = self._read_csv(p["folder"], p["encoder_csv"])
            self.create_timer(1.0 / p["fps"], self._on_folder_tick)
        self.create_timer(1.0, self._publish_diagnostics)

    # --- parameters ---
    def _declare_parameters(self) -> dict:
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        p = {
            "source": d("source", "sim", "'sim' (camera simulation), 'device' (OpenCV VideoCapture) or 'folder'"),
            "device": d("device", "0", "device mode: VideoCapture index, URL or video file"),
            "folder": d("folder", "", "folder mode: directory of the images"),
            "encoder_csv": d("encoder_csv", "encoders.csv",
                             "folder mode: CSV file,encoder_count,light_index (relative to folder)"),
            "fps": d("fps", 30.0, "device/folder mode: frame rate [Hz]; sim: camera frame rate for triggering"),
            "species": d("species", "beech", f"sim: wood species ({', '.join(SPECIES)})"),
            "exposure_s": d("exposure_s", 1e-3, "exposure time [s], 35e-6..1 (Appendix E: 35 us and up)"),
            "gain_db": d("gain_db", 0.0, "sim: camera gain [dB], 0..24.4 (Appendix E)"),
            "bits": d("bits", 8, "ADC bits: 8 (mono8) or 12 (12-bit data in mono16)"),
            "seed": d("seed", 0, "sim: noise and wood texture seed, >= 0"),
            "lights": d("lights", 2, "lights cycled per trigger: 2 (PS pair) or 3 (third light for albedo)"),
            "zenith_deg": d("zenith_deg", ZENITH_DEG, "light zenith angle [deg]"),
            "azimuths_deg": d("azimuths_deg", list(AZIMUTHS_DEG), "light azimuths from image +x [deg], per light"),
            "view_offset_mm": d("view_offset_mm", 100.0,
                                "sim: table travel from the cutterhead axis to the camera axis [mm]"),
            "width_px": d("width_px", 1292, "image width [px] (columns along the feed)"),
            "height_px": d("height_px", 964, "image height [px]"),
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
        if p["lights"] not in (2, 3):
            raise ValueError(f"parameter lights = {p['lights']}: expected 2 or 3")
        if len(p["azimuths_deg"]) < p["lights"]:
            raise ValueError(f"parameter azimuths_deg has {len(p['azimuths_deg'])} entries: expected one per "
                             f"light ({p['lights']})")
        if not 0 < p["zenith_deg"] < 90:
            raise ValueError(f"parameter zenith_deg = {p['zenith_deg']}: expected 0 < zenith < 90 deg")
        if problem := ps_azimuths_problem(p["azimuths_deg"]):
            raise ValueError(f"parameter azimuths_deg = {problem}")
        for name in ("width_px", "height_px"):
            if not 16 <= p[name] <= 8192:
                raise ValueError(f"parameter {name} = {p[name]}: expected 16..8192 px")
        for name, most in (("fps", 1000.0), ("fov_mm", 2000.0), ("view_offset_mm", 5000.0)):
            if not (math.isfinite(p[name]) and 0 < p[name] <= most):
                raise ValueError(f"parameter {name} = {p[name]}: expected 0 < value <= {most:g}")
        if not 35e-6 <= p["exposure_s"] <= 1.0:
            raise ValueError(f"parameter exposure_s = {p['exposure_s']}: expected 35e-6..1 s")
        if not 0.0 <= p["gain_db"] <= 24.4:
            raise ValueError(f"parameter gain_db = {p['gain_db']}: expected 0..24.4 dB")
        for name in ("max_frames", "trigger_step_counts", "seed"):
            if p[name] < 0:
                raise ValueError(f"parameter {name} = {p[name]}: expected >= 0")
        half_view = p["fov_mm"] / 2.0
        if p["source"] == "sim" and not p["view_offset_mm"] > half_view:
            raise ValueError(f"parameter view_offset_mm = {p['view_offset_mm']}: expected > {half_view:g} mm "
                             "(half the field of view: the camera must look at cut surface only)")
        return p

    # --- publishing ---
    def _camera_frame(self, image, light: int, count: int) -> cs.SimFrame:
        """A device/folder image described like a simulated frame (no simulation truth)."""
        return cs.SimFrame(image, int(light), float(self.light_config.azimuths_deg[light]),
                           float(self.light_config.zenith_deg), int(count), float(self.p["exposure_s"]),
                           float(self.camera.px_per_mm), float("nan"), 0.0)

    def _publish(self, frame: cs.SimFrame, stamp: Time | None):
        self.pub.publish(frame_message(frame, self.frames_published, stamp))
        self.frames_published += 1
        now = time.monotonic()
        if self._first_frame_wall is None:
            self._first_frame_wall = now
        self._last_frame_wall = now
        if self.max_frames and self.frames_published >= self.max_frames:
            self.finished = True

    def frame_rate_hz(self) -> float:
        """Mean rate of the frames published so far (wall clock)."""
        if self.frames_published < 2:
            return float("nan")
        return (self.frames_published - 1) / max(self._last_frame_wall - self._first_frame_wall, 1e-9)

    # --- simulation ---
    def _on_ground_truth(self, msg: SurfaceProfile):
        if msg.source != SurfaceProfile.SOURCE_GROUND_TRUTH:
            return
        try:
            self.track.add_profile(msg.start_position_mm, msg.sample_spacing_mm, np.asarray(msg.heights))
        except cs.CameraSimError as exc:
            self.get_logger().warning(f"ground-truth profile ignored: {exc}")
            return
        self.ground_truth_profiles += 1
        if self.track.scene is None:  # warm up: make the first albedo chunks before triggers need them
            first, last = self.track.coverage_mm
            self.track.scene_for(first, min(last, first + self.camera.fov_mm))
        self._trigger()

    def _on_feed(self, msg: FeedSample):
        if self._feed is not None and msg.position_counts < self._feed.position_counts - 1:
            self.next_trigger = None  # table moved back (new run): start triggering afresh
        self._prev_feed, self._feed = self._feed, msg
        if self.source == "sim":
            self._ensure_sim(msg.mm_per_count)
            self._trigger()

    def _ensure_sim(self, mm_per_count: float):
        """The camera sim with the feed encoder's calibration (frames carry its counts)."""
        if not (math.isfinite(mm_per_count) and mm_per_count > 0):
            return
        cam = self.camera
        px_per_count = mm_per_count * cam.px_per_mm
        if self.sim is not None and math.isclose(self.sim.camera.px_per_count, px_per_count, rel_tol=1e-12):
            return
        self.camera = cs.CameraConfig(width_px=cam.width_px, height_px=cam.height_px, fov_mm=cam.fov_mm,
                                      bits=cam.bits, px_per_count=px_per_count)
        self.sim = cs.CameraSim(None, self.camera, self.light_config,
                                view_offset_mm=self.p["view_offset_mm"], seed=self.p["seed"] + 1)

    def _trigger_stamp(self, count: int) -> Time:
        a, b = self._prev_feed, self._feed
        if a is None or b.position_counts == a.position_counts:
            return b.stamp
        ta, tb = _seconds(a.stamp), _seconds(b.stamp)
        f = (count - a.position_counts) / (b.position_counts - a.position_counts)
        return _stamp(ta + min(max(f, 0.0), 1.0) * (tb - ta))

    def _trigger(self):
        """Fire every trigger the encoder has passed whose view is on the cut ground truth."""
        if self.sim is None or self._feed is None or self.track.coverage_mm is None or self.finished:
            return
        feed = self._feed
        speed = float(feed.speed_mm_s)
        if not speed > 0:
            return  # the trigger counts forward feed only (stopped or reversing: no frames)
        exposure = self.p["exposure_s"]
        step = self.p["trigger_step_counts"] or cs.trigger_step_counts(
            speed, self.camera, 1.0 / self.p["fps"])
        if self.next_trigger is None:
            self.next_trigger = int(feed.position_counts)
        while self.next_trigger <= feed.position_counts and not self.finished:
            count = self.next_trigger
            mid = count * self.camera.mm_per_count + speed * (self.camera.trigger_latency_s + exposure / 2.0)
            lo, hi = self.sim.view_range_mm(mid, speed * exposure)
            first, last = self.track.coverage_mm
            if lo < first:
                self.triggers_out_of_view += 1
                self.next_trigger = count + step
                continue
            if hi > last:
                return  # the cut surface under the camera has not arrived yet: hold this trigger
            self.sim.scene = self.track.scene_for(lo, hi)
            t0 = time.perf_counter()
            light = self.frames_published % self.lights
            f = self.sim.frame(count, light, speed_mm_s=speed, exposure_s=exposure, gain_db=self.p["gain_db"])
            self.render_s += time.perf_counter() - t0
            self._publish(f, self._trigger_stamp(count))
            self.track.forget_before(lo - 5.0)
            self.next_trigger = count + step

    # --- device and folder ---
    def _open_device(self, device: str):
        import cv2
        if not device.strip():
            raise ValueError("parameter device is empty: expected a camera index, URL or video file")
        try:  # OpenCV's own probing messages would add lines to stderr
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        except AttributeError:
            pass
        target = int(device) if device.strip().isdigit() else device
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            raise ValueError(f"parameter device = {device!r}: cannot open it with OpenCV VideoCapture; "
                             "expected a camera index, URL or readable video file")
        self._capture = cap

    def _encoder_now(self) -> int:
        return int(self._feed.position_counts) if self._feed is not None else 0

    def _on_device_tick(self):
        if self.finished:
            return
        import cv2
        ok, img = self._capture.read()
        if not ok or img is None:
            self.get_logger().info("device: no more frames")
            self.finished = True
            return
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if img.dtype not in (np.uint8, np.uint16):
            self.unreadable += 1
            return
        stamp = self._feed.stamp if self._feed is not None else self.get_clock().now().to_msg()
        light = self.frames_published % self.lights
        self._publish(self._camera_frame(img, light, self._encoder_now()), stamp)

    @staticmethod
    def _read_csv(folder: str, name: str) -> list:
        if not folder or not os.path.isdir(folder):
            raise ValueError(f"parameter folder = {folder!r}: expected an existing directory of images")
        path = name if os.path.isabs(name) else os.path.join(folder, name)
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                reader = csv.DictReader(fh)
                missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
                if missing:
                    raise ValueError(f"parameter encoder_csv = {path}: columns {reader.fieldnames}; "
                                     f"expected {','.join(CSV_COLUMNS)}")
                rows = []
                for line, row in enumerate(reader, start=2):
                    try:
                        rows.append((os.path.join(folder, row["file"]), int(row["encoder_count"]),
                                     int(row["light_index"])))
                    except (TypeError, ValueError):
                        raise ValueError(f"encoder_csv {path} line {line}: {row}; expected a file name and "
                                         "integer encoder_count and light_index") from None
        except OSError as exc:
            raise ValueError(f"parameter encoder_csv = {path}: cannot read ({exc.strerror or exc})") from None
        if not rows:
            raise ValueError(f"encoder_csv {path}: no rows; expected one line per image")
        return rows

    def _on_folder_tick(self):
        if self.finished:
            return
        import cv2
        if not self._rows:
            self.finished = True
            return
        path, count, light = self._rows.pop(0)
        img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 2 or img.dtype not in (np.uint8, np.uint16) \
                or not 0 <= light < len(self.light_config.azimuths_deg):
            self.unreadable += 1
            self.get_logger().warning(f"folder: {path} skipped (unreadable, not a mono 8/16-bit image, "
                                      f"or light {light} unknown)")
            return
        self._publish(self._camera_frame(img, light, count), self.get_clock().now().to_msg())

    # --- status ---
    def counters(self) -> dict:
        return {"frames_published": self.frames_published, "triggers_out_of_view": self.triggers_out_of_view,
                "unreadable": self.unreadable, "ground_truth_profiles": self.ground_truth_profiles,
                "ground_truth_gaps": self.track.resets if self.track is not None else 0,
                "frame_rate_hz": round(self.frame_rate_hz(), 2) if self.frames_published > 1 else 0.0,
                "render_ms_mean": round(1e3 * self.render_s / self.frames_published, 2)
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
        if self._capture is not None:
            self._capture.release()
            self._capture = None
        return super().destroy_node()


def main(argv=None) -> int:
    return run_node(DpsCameraNode, argv)


if __name__ == "__main__":
    sys.exit(main())
