"""dps_pipeline: PhotometricFrames in, measured SurfaceProfile and SurfaceQuality out (thesis ch. 4).

A ROS shell over ``pair_pipeline.PairPipeline`` (pairing, registration, reconstruction, placement,
stitching, knife attribution; the in-process scenarios call the same class): frames are decoded
(mono8/mono16) and handed to it, FeedSamples and SpindleSamples feed its encoder log, the latched
ground-truth profile its machining parameters; each stitched profile it completes is published as a
SurfaceProfile and its marks as a SurfaceQuality.  Skipped frames are counted per reason (``counters()``).

Diagnostics: "dps_pipeline: pipeline" (hardware_id "dps-camera") at 1 Hz and at once on ERROR: the frames
used per second against the rate the camera sends them (arrived + lost, from frame_index gaps), pairs,
skips per reason, busy fraction, ``saturated_fraction`` (the last frame's pixels at full scale) and
``saturated_fraction_max`` (the window's largest).  Levels: ``planer_tools.diagnostics.pipeline_level``
(ERROR every frame skipped, STALE no frame for 3 s, WARN frames lost, skipped or falling behind), and WARN
when a frame of the window had more than ``saturated_warn_fraction`` of its pixels saturated (highlights are
masked out of the reconstruction; frames or pairs beyond ``max_untrusted_column_fraction`` /
``max_highlight_fraction`` are skipped as ``saturated``); and WARN while near lights (``light_positions_mm``)
have no flats (``flat1``/``flat2``: ``near_light.no_flats_warning`` says what it costs).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image

from planer_msgs.msg import (FeedSample, MachiningParameters, PhotometricFrame, SpindleSample, SurfaceProfile,
                             SurfaceQuality)
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare, knife_positions_problem
from planer_tools.machine_facts import TABLE_8_7_KNIFE_COUNTS

from .lighting import AZIMUTHS_DEG, ZENITH_DEG, ps_azimuths_problem
from .pair_pipeline import SATURATED_WARN_FRACTION, SKIP_REASONS, Frame, Machining, PairPipeline, PipelineConfig
from .saturation import MAX_MASKED_FRACTION, MAX_UNTRUSTED_COLUMN_FRACTION

__all__ = ["DpsPipelineNode", "image_from_msg", "SKIP_REASONS", "main"]

DIAGNOSTIC_TASK = "pipeline"     # status name "dps_pipeline: pipeline"
HARDWARE_ID = "dps-camera"        # the camera (and its lights) whose frames it measures
ENCODINGS = {"mono8": np.dtype(np.uint8), "mono16": np.dtype(np.uint16)}


def image_from_msg(msg: Image):
    """(array, "", "") for a mono8/mono16 image, else (None, reason, detail)."""
    dtype = ENCODINGS.get(msg.encoding)
    if dtype is None:
        return None, "wrong_type", f"encoding {msg.encoding!r}; expected one of {', '.join(ENCODINGS)}"
    row = int(msg.width) * dtype.itemsize
    size = len(msg.data)
    if msg.step < row or size != int(msg.step) * int(msg.height):
        return None, "corrupt_data", (f"{size} bytes for {msg.width} x {msg.height} {msg.encoding} with step "
                                      f"{msg.step}; expected step >= {row} and step x height bytes")
    raw = np.frombuffer(msg.data, np.uint8).reshape(int(msg.height), int(msg.step))[:, :row]
    order = ">" if msg.is_bigendian else "<"
    img = np.ascontiguousarray(raw).view(dtype.newbyteorder(order)).reshape(int(msg.height), int(msg.width))
    return img.astype(dtype, copy=False), "", ""


class DpsPipelineNode(Node):
    def __init__(self, **kwargs):
        super().__init__("dps_pipeline", **kwargs)
        p = self._declare_parameters()
        self.p = p
        cfg = PipelineConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in p.items()})
        self.core = PairPipeline(cfg, on_skip=self._log_skip, on_warning=self._log_warning)
        self.profiles_published = 0
        self.qualities_published = 0

        self.profile_pub = self.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
        self.quality_pub = self.create_publisher(SurfaceQuality, contract.SURFACE_QUALITY, contract.RESULTS)
        self.frames_lost = 0          # frame_index gaps: frames the camera sent that never arrived
        self._last_index: int | None = None
        self._last_frame_s: float | None = None
        self._diag_base = (time.monotonic(), 0, 0, 0, 0, 0.0)   # t, frames, lost, skipped, pairs, process_s
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, HARDWARE_ID, self._judge)
        self.create_subscription(PhotometricFrame, contract.PHOTOMETRIC_FRAME, self._on_frame, contract.SENSOR_FRAMES)
        # one driver: a second one's samples are refused (planer_tools.first_source)
        streams = ((FeedSample, contract.FEED_SAMPLE, self._on_feed),
                   (SpindleSample, contract.SPINDLE_SAMPLE, self._on_spindle))
        self._sources = [first_source_subscription(self, t, topic, cb, contract.CONTROL_STREAM)[1]
                         for t, topic, cb in streams]
        self.create_subscription(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self._on_ground_truth,
                                 contract.LATCHED)

    # the core's state, as the node has always shown it
    frames = property(lambda self: self.core.frames)
    pairs = property(lambda self: self.core.pairs)
    skipped = property(lambda self: self.core.skipped)
    last_skip = property(lambda self: self.core.last_skip)
    albedo_sd = property(lambda self: self.core.albedo_sd)
    albedo_triplets = property(lambda self: self.core.albedo_triplets)

    # --- parameters ---
    def _declare_parameters(self) -> dict:
        # Every parameter is read once, into the PipelineConfig: read-only, so that a set at run time is
        # refused ("read-only") rather than accepted and ignored.
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        p = {
            "px_per_count": d("px_per_count", 0.0,
                              "encoder calibration [px/count] (0 = frame px_per_mm x mm_per_count)"),
            "mm_per_count": d("mm_per_count", 0.0, "feed encoder resolution [mm/count] (0 = from FeedSample)"),
            "zenith_deg": d("zenith_deg", ZENITH_DEG, "light zenith angle [deg]"),
            "azimuths_deg": d("azimuths_deg", list(AZIMUTHS_DEG), "azimuth of lights 0, 1(, 2) from image +x [deg]"),
            "k1": d("k1", -0.11749, "radial lens distortion, normalised coordinates (Appendix A, eq. 4.12), -1..1",
                    float_range=(-1.0, 1.0)),
            "knife_radius_mm": d("knife_radius_mm", 0.0, "knife radius for absolute heights [mm] (0 = unknown)"),
            "radius_from_ground_truth": d("radius_from_ground_truth", False,
                                          "with knife_radius_mm 0: use the ground truth's knife radii"),
            "rpm": d("rpm", 0.0, "spindle speed while cutting [rpm] (0 = ground truth, else SpindleSample), "
                     "at most 6000", float_range=(0.0, 6000.0)),
            "feed_mm_s": d("feed_mm_s", 0.0, "cutting feed [mm/s] (0 = ground truth, else FeedSample)"),
            "knife_positions_counts": d("knife_positions_counts", list(TABLE_8_7_KNIFE_COUNTS),
                                        "spindle encoder count at which each knife is lowest (0..1999)"),
            "cutterhead_offset_mm": d("cutterhead_offset_mm", 100.0,
                                      "table travel from the cut (cutterhead axis) to the camera axis [mm], 0..5000",
                                      float_range=(0.0, 5000.0)),
            "profile_every_pairs": d("profile_every_pairs", 4, "publish a stitched profile every N pairs"),
            "stitch_taper_mm": d("stitch_taper_mm", 2.0, "feathering of each pair's ends when stitching [mm], 0..50",
                                 float_range=(0.0, 50.0)),
            "width_px": d("width_px", 1292, "expected frame width [px], 16..8192", int_range=(16, 8192)),
            "height_px": d("height_px", 964, "expected frame height [px], 16..8192", int_range=(16, 8192)),
            "bits": d("bits", 12, "significant bits of mono16 frames (12-bit camera data), 9..16",
                      int_range=(9, 16)),
            "max_untrusted_column_fraction": d(
                "max_untrusted_column_fraction", MAX_UNTRUSTED_COLUMN_FRACTION,
                "skip a frame or pair when more than this fraction of its columns keep fewer than a quarter of their "
                "rows out of the (dilated) highlights, 0..1", float_range=(0.0, 1.0)),
            "max_highlight_fraction": d("max_highlight_fraction", MAX_MASKED_FRACTION,
                                        "skip a frame or pair when its masked highlights cover more than this "
                                        "fraction of it, 0..1", float_range=(0.0, 1.0)),
            "saturated_warn_fraction": d("saturated_warn_fraction", SATURATED_WARN_FRACTION,
                                         "diagnostics WARN when a frame has more than this fraction of its pixels "
                                         "at full scale, 0..1", float_range=(0.0, 1.0)),
            "trigger_latency_s": d("trigger_latency_s", 10e-6, "camera trigger latency [s] (deterministic), 0..0.1",
                                   float_range=(0.0, 0.1)),
            "history_samples": d("history_samples", 200000, "spindle/feed samples kept for knife attribution, "
                                 "2..10000000 (200000 = 200 s at 1 kHz)", int_range=(2, 10_000_000)),
            "light_positions_mm": d("light_positions_mm", "collimated", "'collimated' or each light's x,y,z [mm] in "
                                    "the camera frame on the surface, ';' between (near_light)"),
            "flat1": d("flat1", "", "flat of light 0 (planer-flat; same camera, exposure and gain); '' = none"),
            "flat2": d("flat2", "", "flat of light 1; '' = none"),
        }
        if not 0 < p["zenith_deg"] < 90:
            raise ValueError(f"parameter zenith_deg = {p['zenith_deg']}: expected 0 < zenith < 90 deg")
        if problem := ps_azimuths_problem(p["azimuths_deg"]):
            raise ValueError(f"parameter azimuths_deg = {problem}")
        if problem := knife_positions_problem(p["knife_positions_counts"]):
            raise ValueError(problem)
        for name in ("px_per_count", "mm_per_count", "knife_radius_mm", "feed_mm_s"):
            if not (math.isfinite(p[name]) and p[name] >= 0):
                raise ValueError(f"parameter {name} = {p[name]}: expected >= 0 (0 = unknown/automatic)")
        if p["profile_every_pairs"] < 1:
            raise ValueError(f"parameter profile_every_pairs = {p['profile_every_pairs']}: expected >= 1")
        return p

    # --- encoder and machine state ---
    def _on_feed(self, msg: FeedSample):
        self.core.on_feed(msg.sample_index, msg.position_mm, msg.speed_mm_s, msg.mm_per_count)

    def _on_spindle(self, msg: SpindleSample):
        self.core.on_spindle(msg.sample_index, msg.index_seen, msg.revolution, msg.angle_rad, msg.spindle_speed_rpm)

    def _on_ground_truth(self, msg: SurfaceProfile):
        if msg.source == SurfaceProfile.SOURCE_GROUND_TRUTH:
            m = msg.params
            self.core.machining = Machining(int(m.knife_count), tuple(float(r) for r in m.knife_radii_mm),
                                            float(m.spindle_speed_rpm), float(m.feed_speed_mm_s))

    # --- frames ---
    def _log_skip(self, reason: str, detail: str, index=None):
        where = "" if index is None else f"frame_index {index} "
        log = self.get_logger()
        if reason == "missing_partner":  # expected for the first frame of a run
            log.info(f"{where}not paired: {detail}", throttle_duration_sec=1.0)
        else:
            log.warning(f"{where}skipped ({reason}): {detail}", throttle_duration_sec=1.0)

    def _log_warning(self, text: str):
        self.get_logger().warning(text, throttle_duration_sec=5.0)

    def _on_frame(self, msg: PhotometricFrame):
        t0 = time.perf_counter()
        index = int(msg.frame_index)
        if self._last_index is not None and index > self._last_index + 1:
            self.frames_lost += index - self._last_index - 1
        self._last_index = index
        try:
            self._handle_frame(msg)
        finally:
            self.core.process_s += time.perf_counter() - t0
            self.core.frames += 1  # counted once handled: counters() then include its outcome
            self._last_frame_s = time.monotonic()
        self.diagnostics.check()

    def _handle_frame(self, msg: PhotometricFrame):
        img, reason, detail = image_from_msg(msg.image)
        if img is None:
            self.core.skip(reason, detail, msg.frame_index)
            self.core.drop_partner()
            return
        frame = Frame(img, int(msg.frame_index), int(msg.light_index), int(msg.feed_encoder_count),
                      float(msg.px_per_mm), float(msg.exposure_s), msg.image.header.stamp)
        for profile in self.core.add_frame(frame):
            self._publish(profile)

    # --- profiles ---
    def _publish(self, sp):
        m, own = sp.measurement, sp.own
        x, pitch = sp.x_mm, sp.pitch_mm
        um = m.height_units == "um"
        params = MachiningParameters(knife_count=sp.knife_count, knife_radii_mm=list(sp.radii_mm or []),
                                     spindle_speed_rpm=float(sp.rpm or 0.0), feed_speed_mm_s=float(sp.feed_mm_s or 0.0))
        profile = SurfaceProfile(source=SurfaceProfile.SOURCE_MEASURED, sample_spacing_mm=sp.spacing_mm,
                                 start_position_mm=float(x[0]), heights=m.height.tolist(), normalised=not um,
                                 params=params)
        profile.header.stamp = sp.stamp
        profile.header.frame_id = frames.WORKPIECE
        mk = m.marks
        quality = SurfaceQuality(header=profile.header, source=SurfaceProfile.SOURCE_MEASURED,
                                 mark_x_mm=mk.x_mm.tolist(), mark_width_mm=mk.width_mm.tolist(),
                                 mark_height_um=mk.height_um.tolist(), heights_normalised=not um,
                                 mark_knife=mk.knife.tolist(), mark_revolution=mk.revolution.tolist(),
                                 desired_pitch_mm=float(pitch) if pitch else math.nan,
                                 width_sd_mm=float(m.width_sd_mm), rmax_um=float(m.rmax) if um else math.nan,
                                 visible_knives=sp.visible_knives, mark_left_mm=mk.left_mm.tolist(),
                                 mark_right_mm=mk.right_mm.tolist(),
                                 mark_bottom_um=np.where(own, mk.bottom_um,
                                                         np.nan).tolist())
        self.profile_pub.publish(profile)
        self.profiles_published += 1
        self.quality_pub.publish(quality)
        self.qualities_published += 1

    # --- status ---
    def counters(self) -> dict:
        c = self.core.counters()
        out = {"frames": c.pop("frames"), "pairs": c.pop("pairs"), "profiles_published": self.profiles_published,
               "qualities_published": self.qualities_published}
        out.update(c)
        return out

    def _judge(self, advance: bool):
        """(level, message, values) over the window since the last 1 Hz report; ``advance`` starts the next."""
        now = time.monotonic()
        c = self.counters()
        t0, frames0, lost0, skipped0, pairs0, busy0 = self._diag_base
        sat_max = self.core.saturated_fraction_max
        if advance:
            self._diag_base = (now, c["frames"], self.frames_lost, c["skipped"], c["pairs"], self.core.process_s)
            self.core.reset_saturation()
        w = diag.PipelineWindow(window_s=max(now - t0, 1e-6), frames=c["frames"] - frames0,
                                lost=self.frames_lost - lost0, skipped=c["skipped"] - skipped0,
                                pairs=c["pairs"] - pairs0, busy_s=self.core.process_s - busy0,
                                since_frame_s=None if self._last_frame_s is None else now - self._last_frame_s,
                                last_skip=self.last_skip)
        level, message = diag.pipeline_level(w)
        warn_sat = self.p["saturated_warn_fraction"]
        if sat_max > warn_sat:
            level = max(level, diag.WARN)   # ERROR and STALE stay
            message += (f"; highlights: {100 * sat_max:.1f} % of a frame's pixels saturated (above "
                        f"{100 * warn_sat:g} %; masked out, shorter exposure or less gain advised)")
        if self.core.lights_warning:
            level = max(level, diag.WARN)
            message += "; " + self.core.lights_warning
        if math.isfinite(self.albedo_sd):
            message += f"; albedo SD {self.albedo_sd:.4f}"
        for problem in filter(None, (s.problem for s in self._sources)):
            level, message = diag.ERROR, f"{problem}; " + message
        values = dict(c)
        values.update({"frames_lost": self.frames_lost, "window_s": w.window_s, "frames_in_window": w.frames,
                       "frames_lost_in_window": w.lost, "skipped_in_window": w.skipped, "pairs_in_window": w.pairs,
                       "frame_rate_hz": w.frames / w.window_s, "used_rate_hz": w.used_rate_hz,
                       "expected_rate_hz": w.arrival_rate_hz, "pair_rate_hz": w.pairs / w.window_s,
                       "busy_fraction": w.busy_s / w.window_s,
                       "since_last_frame_s": "never" if w.since_frame_s is None else w.since_frame_s,
                       "albedo_sd": f"{self.albedo_sd:.5f}", "last_skip": self.last_skip or "none",
                       "saturated_fraction": round(self.core.saturated_fraction, 5),
                       "saturated_fraction_max": round(sat_max, 5),
                       "light_positions_mm": self.p["light_positions_mm"], "flats": self.core.flats is not None})
        return level, message, values


def main(argv=None) -> int:
    return run_node(DpsPipelineNode, argv)


if __name__ == "__main__":
    sys.exit(main())
