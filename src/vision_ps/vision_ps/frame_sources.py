"""Where the ``dps_camera`` node's frames come from: one interface, three sources (thesis 4.6.1).

- ``SimFrameSource``: the camera simulation looking at the ground truth, stitched into a growing scene
  (``SceneTrack``).  Its set-up (frame rate, rows, exposure, strobe, sensor timing) is checked when it is
  made (``camera_setup``: refused if the sensor cannot do it, or cannot take pairs at the parameter
  ``feed_speed_mm_s`` when given) and again at every feed speed seen (a warning, and the numbers in the
  counters).  Hardware triggering: one trigger every ``trigger_step_counts`` counts (0: the fewest
  that keep frames a frame period apart, ``camera_sim.trigger_step_counts``); a frame carries the exact
  count it was triggered at, so lost feed samples delay frames but never misplace them.  A trigger whose
  view (mid-exposure table ``count * mm/count + v (latency + exposure / 2)``, widened by the blur) is not
  all on cut ground truth is skipped (workpiece not yet in view) or held until the cut arrives.
- ``DeviceFrameSource``: an OpenCV VideoCapture (index, URL or video file); the count is the latest feed
  sample's (software latched, not exact).
- ``FolderFrameSource``: images listed in a CSV ``file,encoder_count,light_index``.

Every source answers ``on_feed``, ``add_ground_truth`` and ``poll`` with the frames now due, an iterable of
``camera_sim.SimFrame`` (device and folder images carry no simulation truth).  The sim renders lazily, one
frame per step of the iteration, so the node publishes each before the next is rendered (a burst would
overrun the frame topic's depth-4 queue).  A source cycles the lights by frame order (folder: the CSV's) and
is ``finished`` after ``max_frames`` frames (0: never) or at the end of a file.  ``polled`` sources are read
at the node's frame rate; ``stamp_by`` says how the node stamps a frame: ``trigger`` (feed stamps
interpolated at its count), ``feed`` (the latest feed sample's) or ``clock`` (now).  ``make_frame_source``
picks one from the node's parameters.  While the node is inactive it passes feed samples to ``idle`` (no
frames) and the ground truth as before; ``resume`` restarts triggering.  No ROS.
"""
from __future__ import annotations

import csv
import dataclasses
import logging
import math
import os
import time
from collections.abc import Iterable, Iterator

import cv2
import numpy as np

from . import camera_setup as setup_mod
from . import camera_sim as cs
from .scene_track import SceneTrack

__all__ = ["SOURCES", "CSV_COLUMNS", "GUPPY_TIMING_US", "FrameSource", "SimFrameSource", "DeviceFrameSource",
           "FolderFrameSource", "make_frame_source", "sim_camera_seed"]

SOURCES = ("sim", "device", "folder")
CSV_COLUMNS = ("file", "encoder_count", "light_index")
_G = setup_mod.GUPPY_PRO_F125
GUPPY_TIMING_US = (_G.overhead_us, _G.line_us, _G.dump_line_us, float(_G.rows_total))   # sensor_timing_us default


def sim_camera_seed(seed: int) -> int:
    """The seed of the sim source's ``CameraSim`` (its sensor's PRNU) for the node's ``seed``: flats of the same
    simulated camera are taken with it (``flat_sim``)."""
    return int(seed) + 1


class FrameSource:
    """The frames of one camera source; subclasses override the hooks their source reacts to."""

    polled = False              # True: the node calls ``poll`` at its frame rate
    wants_ground_truth = False  # True: the node passes ground-truth profiles to ``add_ground_truth``
    stamp_by = "clock"          # "trigger", "feed" or "clock" (see the module docstring)

    def __init__(self, camera: cs.CameraConfig | None = None, lights: cs.LightConfig | None = None, *,
                 cycle: int = 2, exposure_s: float = 1e-3, max_frames: int = 0, logger=None):
        self.camera = camera or cs.CameraConfig()
        self.lights = lights or cs.LightConfig()
        self.cycle = int(cycle)         # lights cycled by frame order: 2 (PS pair) or 3 (with the albedo light)
        self.exposure_s = float(exposure_s)
        self.max_frames = int(max_frames)
        self.log = logger or logging.getLogger(__name__)
        self.frames = 0                 # frames given out
        self.finished = False
        self.unreadable = 0             # device/folder images that could not be read
        self.triggers_out_of_view = 0   # sim: field of view not all on cut surface, no frame
        self.ground_truth_profiles = 0
        self.render_s = 0.0
        self.position_counts = None     # of the latest feed sample

    # --- the hooks (each returns the frames now due) ---
    def on_feed(self, position_counts: int, speed_mm_s: float, mm_per_count: float) -> Iterable[cs.SimFrame]:
        """A feed-encoder sample."""
        self.position_counts = position_counts
        return []

    def add_ground_truth(self, start_mm: float, spacing_mm: float, heights_um) -> Iterable[cs.SimFrame]:
        """A block of the cut surface's ground truth (workpiece x from ``start_mm``)."""
        return []

    def poll(self) -> Iterable[cs.SimFrame]:
        """The node's frame timer."""
        return []

    def idle(self, position_counts: int, speed_mm_s: float, mm_per_count: float) -> None:
        """A feed-encoder sample while the node publishes no frames: no trigger, nothing rendered."""
        self.position_counts = position_counts

    def resume(self) -> None:
        """Frames again after ``idle``: triggering starts afresh at the next feed sample."""

    def close(self) -> None:
        pass

    def counters(self) -> dict:
        return {"triggers_out_of_view": self.triggers_out_of_view, "unreadable": self.unreadable,
                "ground_truth_profiles": self.ground_truth_profiles, "ground_truth_gaps": 0}

    # --- helpers ---
    def _next_light(self) -> int:
        return self.frames % self.cycle

    def _emit(self, frame: cs.SimFrame) -> cs.SimFrame:
        self.frames += 1
        if self.max_frames and self.frames >= self.max_frames:
            self.finished = True
        return frame

    def _image_frame(self, image, light: int, count: int) -> cs.SimFrame:
        """A device/folder image described like a simulated frame (no simulation truth); its exposure is the
        lit time (the strobe pulse if ``strobe_us``), so the pipeline places it at mid-light."""
        lit_s = self.camera.strobe_us * 1e-6 if self.camera.strobe_us else self.exposure_s   # as a sim frame's
        return cs.SimFrame(image, int(light), float(self.lights.azimuths_deg[light]), float(self.lights.zenith_deg),
                           int(count), float(lit_s), float(self.camera.px_per_mm), float("nan"), 0.0)


class SimFrameSource(FrameSource):
    """The camera simulation over the streamed ground truth, triggered by the feed encoder."""

    wants_ground_truth = True
    stamp_by = "trigger"

    def __init__(self, camera=None, lights=None, *, species="beech", gain_db: float = 0.0, seed: int = 0,
                 view_offset_mm: float = 100.0, fps: float = 30.0, trigger_step_counts: int = 0,
                 timing: setup_mod.SensorTiming | None = None,
                 mark_pitch_mm: float = setup_mod.DEFAULT_PITCH_MM, **common):
        super().__init__(camera, lights, **common)
        self.gain_db = gain_db
        self.seed = int(seed)
        self.view_offset_mm = view_offset_mm
        self.fps = fps
        self.trigger_step = trigger_step_counts
        try:
            self.track = SceneTrack(self.camera, lights=self.lights, species=species, exposure_s=self.exposure_s,
                                       gain_db=gain_db, seed=self.seed)
        except cs.CameraSimError as exc:
            raise ValueError(f"camera simulation: {exc}") from None
        self.setup = setup_mod.CameraSetup(fps=float(fps), exposure_us=self.exposure_s * 1e6,
                                           rows=self.camera.height_px, strobe_us=self.camera.strobe_us,
                                           strobe_overdrive=self.camera.strobe_overdrive,
                                           width_px=self.camera.width_px, fov_mm=self.camera.fov_mm, lights=self.cycle,
                                           timing=timing or setup_mod.GUPPY_PRO_F125)
        self.mark_pitch_mm = float(mark_pitch_mm)   # the blur is judged against marks this far apart
        self.setup_check = None         # check_setup at the latest feed speed (``_check_speed``)
        self.sim = None                 # made with the feed encoder's calibration (``_ensure_sim``)
        self.next_trigger = None
        self._feed = None               # (position_counts, speed_mm_s) of the latest feed sample

    def counters(self) -> dict:
        out = {**super().counters(), "ground_truth_gaps": self.track.resets}
        c = self.setup_check
        if c is not None:
            out.update(setup_ok=c.ok, frame_spacing_mm=round(c.spacing_mm, 3), pair_common_px=c.common_px,
                       blur_px=round(c.blur_px, 3))
        return out

    def add_ground_truth(self, start_mm, spacing_mm, heights_um):
        try:
            self.track.add_profile(start_mm, spacing_mm, np.asarray(heights_um))
        except cs.CameraSimError as exc:
            self.log.warning(f"ground-truth profile ignored: {exc}")
            return []
        self.ground_truth_profiles += 1
        if self.track.scene is None:  # warm up: make the first albedo chunks before triggers need them
            first, last = self.track.coverage_mm
            self.track.scene_for(first, min(last, first + self.camera.fov_mm))
        return self._trigger()

    def on_feed(self, position_counts, speed_mm_s, mm_per_count):
        if self._feed is not None and position_counts < self._feed[0] - 1:
            self.next_trigger = None  # table moved back (new run): start triggering afresh
        self._feed = (position_counts, speed_mm_s)
        self._ensure_sim(mm_per_count)
        return self._trigger()

    def idle(self, position_counts, speed_mm_s, mm_per_count):
        """Feed position and calibration kept; the ground truth the camera has passed is forgotten (the rest
        stays for when frames resume, so memory is bounded however long the node is inactive)."""
        super().idle(position_counts, speed_mm_s, mm_per_count)
        self._feed = (position_counts, speed_mm_s)
        self._ensure_sim(mm_per_count)
        self.next_trigger = None
        if self.sim is not None and self.track.coverage_mm is not None:
            lo, _ = self.sim.view_range_mm(position_counts * self.camera.mm_per_count)
            self.track.forget_before(lo - 5.0)

    def resume(self):
        self.next_trigger = None

    def _check_speed(self, speed_mm_s: float) -> None:
        """The set-up check (``camera_setup``) at this feed speed, redone after a 10 % change of speed and
        logged when it turns unworkable; the latest result is ``setup_check`` (reported on /diagnostics)."""
        last = self.setup_check
        if last is not None and abs(speed_mm_s - last.speed_mm_s) <= 0.1 * max(last.speed_mm_s, 1e-9):
            return
        self.setup_check = setup_mod.check_setup(speed_mm_s, self.setup, self.mark_pitch_mm)
        if not self.setup_check.ok and (last is None or last.ok):
            self.log.warning(f"camera set-up cannot take pairs at {speed_mm_s:g} mm/s: "
                             f"{'; '.join(self.setup_check.problems)}; try {'; '.join(self.setup_check.suggestions)}")

    def _ensure_sim(self, mm_per_count: float):
        """The camera sim with the feed encoder's calibration (frames carry its counts)."""
        if not (math.isfinite(mm_per_count) and mm_per_count > 0):
            return
        cam = self.camera
        px_per_count = mm_per_count * cam.px_per_mm
        if self.sim is not None and math.isclose(self.sim.camera.px_per_count, px_per_count, rel_tol=1e-12):
            return
        self.camera = dataclasses.replace(cam, px_per_count=px_per_count)
        self.sim = cs.CameraSim(None, self.camera, self.lights, view_offset_mm=self.view_offset_mm,
                                seed=sim_camera_seed(self.seed))

    def _trigger(self) -> Iterator[cs.SimFrame]:
        """Fire every trigger the encoder has passed whose view is on the cut ground truth (lazily)."""
        if self.sim is None or self._feed is None or self.track.coverage_mm is None or self.finished:
            return
        position, speed = self._feed[0], float(self._feed[1])
        if not speed > 0:
            return  # the trigger counts forward feed only (stopped or reversing: no frames)
        exposure = self.exposure_s
        cam = self.camera
        lit_s = cam.strobe_us * 1e-6 if cam.strobe_us else exposure        # what the image integrates
        lit_mid_s = cam.strobe_delay_us * 1e-6 + lit_s / 2.0 if cam.strobe_us else exposure / 2.0
        self._check_speed(speed)
        step = self.trigger_step or cs.trigger_step_counts(speed, self.camera, 1.0 / self.fps)
        if self.next_trigger is None:
            self.next_trigger = int(position)
        while self.next_trigger <= position and not self.finished:
            count = self.next_trigger
            mid = count * cam.mm_per_count + speed * (cam.trigger_latency_s + lit_mid_s)
            lo, hi = self.sim.view_range_mm(mid, speed * lit_s)
            first, last = self.track.coverage_mm
            if lo < first:
                self.triggers_out_of_view += 1
                self.next_trigger = count + step
                continue
            if hi > last:
                return  # the cut surface under the camera has not arrived yet: hold this trigger
            self.sim.scene = self.track.scene_for(lo, hi)
            t0 = time.perf_counter()
            f = self.sim.frame(count, self._next_light(), speed_mm_s=speed, exposure_s=exposure,
                               gain_db=self.gain_db)
            self.render_s += time.perf_counter() - t0
            yield self._emit(f)
            self.track.forget_before(lo - 5.0)
            self.next_trigger = count + step


class DeviceFrameSource(FrameSource):
    """An OpenCV VideoCapture: a camera index, a URL or a video file, read one frame per poll."""

    polled = True
    stamp_by = "feed"

    def __init__(self, device: str, camera=None, lights=None, **common):
        super().__init__(camera, lights, **common)
        self._capture = None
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

    def poll(self):
        if self.finished:
            return []
        ok, img = self._capture.read()
        if not ok or img is None:
            self.log.info("device: no more frames")
            self.finished = True
            return []
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if img.dtype not in (np.uint8, np.uint16):
            self.unreadable += 1
            return []
        count = int(self.position_counts) if self.position_counts is not None else 0
        return [self._emit(self._image_frame(img, self._next_light(), count))]

    def close(self):
        if self._capture is not None:
            self._capture.release()
            self._capture = None


def read_encoder_csv(folder: str, name: str) -> list[tuple[str, int, int]]:
    """(image path, encoder count, light index) per row of the folder's CSV ``file,encoder_count,light_index``."""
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


class FolderFrameSource(FrameSource):
    """Images listed in the folder's encoder CSV, one per poll; unreadable ones are counted and skipped."""

    polled = True
    stamp_by = "clock"

    def __init__(self, folder: str, encoder_csv: str = "encoders.csv", camera=None, lights=None, **common):
        super().__init__(camera, lights, **common)
        self.rows = read_encoder_csv(folder, encoder_csv)

    def poll(self):
        if self.finished:
            return []
        if not self.rows:
            self.finished = True
            return []
        path, count, light = self.rows.pop(0)
        img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 2 or img.dtype not in (np.uint8, np.uint16) \
                or not 0 <= light < len(self.lights.azimuths_deg):
            self.unreadable += 1
            self.log.warning(f"folder: {path} skipped (unreadable, not a mono 8/16-bit image, "
                             f"or light {light} unknown)")
            return []
        return [self._emit(self._image_frame(img, light, count))]


def make_frame_source(p, logger=None) -> FrameSource:
    """The source named by ``p["source"]``, set up from ``p``, the dps_camera parameters by name."""
    camera = cs.CameraConfig(width_px=p["width_px"], height_px=p["height_px"], fov_mm=p["fov_mm"], bits=p["bits"],
                             fps=p["fps"], exposure_us=p["exposure_s"] * 1e6, strobe_us=p.get("strobe_us", 0.0),
                             strobe_overdrive=p.get("strobe_overdrive", 1.0))
    lights = cs.LightConfig(zenith_deg=p["zenith_deg"], azimuths_deg=tuple(p["azimuths_deg"]),
                            positions_mm=p.get("light_positions"), falloff_exponent=p.get("led_falloff_exponent", 0.0))
    common = dict(cycle=p["lights"], exposure_s=p["exposure_s"], max_frames=p["max_frames"], logger=logger)
    if p["source"] == "sim":
        try:
            camera.validate()
        except cs.CameraSimError as exc:
            raise ValueError(f"camera: {exc}") from None
        timing = setup_mod.GUPPY_PRO_F125
        t = [float(v) for v in p.get("sensor_timing_us", GUPPY_TIMING_US)]
        if t != list(GUPPY_TIMING_US):
            if len(t) != 4 or not all(math.isfinite(v) and v >= 0 for v in t) or t[3] < p["height_px"]:
                raise ValueError(f"parameter sensor_timing_us = {t}: expected [overhead, line, dump line, lines "
                                 f"clocked] in us (>= 0; lines >= height_px {p['height_px']})")
            timing = setup_mod.SensorTiming(name="the sensor_timing_us model", overhead_us=t[0], line_us=t[1],
                                            dump_line_us=t[2], rows_total=int(t[3]), rows_max=int(t[3]))
        src = SimFrameSource(camera, lights, species=p["species"], gain_db=p["gain_db"], seed=p["seed"],
                             view_offset_mm=p["cutterhead_offset_mm"], fps=p["fps"],
                             trigger_step_counts=p["trigger_step_counts"], timing=timing,
                             mark_pitch_mm=p.get("mark_pitch_mm", setup_mod.DEFAULT_PITCH_MM), **common)
        if problems := src.setup.problems():
            raise ValueError("camera set-up: " + "; ".join(problems))
        if p.get("feed_speed_mm_s", 0.0) > 0:
            try:
                src.setup_check = setup_mod.check_setup(p["feed_speed_mm_s"], src.setup,
                                                        src.mark_pitch_mm).raise_if_unworkable()
            except setup_mod.SetupError as exc:
                raise ValueError(f"camera set-up at feed_speed_mm_s {p['feed_speed_mm_s']:g}: {exc}") from None
        return src
    if p["source"] == "device":
        return DeviceFrameSource(p["device"], camera, lights, **common)
    if p["source"] == "folder":
        return FolderFrameSource(p["folder"], p["encoder_csv"], camera, lights, **common)
    raise ValueError(f"parameter source = {p['source']!r}: expected one of {SOURCES}")
