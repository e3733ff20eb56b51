"""dps_pipeline: PhotometricFrames in, measured SurfaceProfile and SurfaceQuality out (thesis ch. 4).

Each frame is paired with the frame before it (frame_index - 1) when their lights differ; a pair
lit by lights 0 and 1 is registered by the feed-encoder counts between the triggers
(eq. 4.14-4.15, ``registration.shift_from_counts``), reconstructed (``Reconstructor.pair``) and
placed on the workpiece by the encoder (workpiece x = table position at mid-exposure minus
``cutterhead_offset_mm`` minus the image x from the optical axis).  Every
``profile_every_pairs`` pairs the stitched profile (``ProfileStitcher``) is published with its
cuttermarks: heights in um when a knife radius is known (mark curvature, ``marks.height_scale``),
else normalised.  Three consecutive frames under lights 0, 1, 2 give the composite-albedo spread
(section 4.5), reported in the diagnostics.

Knife attribution: SpindleSamples (absolute angle from the index and revolution count) and
FeedSamples (table position) are joined by sample_index into a bounded log of (table position,
spindle angle); a mark was cut when its workpiece x was under the cutterhead, i.e. when the table
was at x (``marks.attribute_marks``).  Knife -1 where the log does not cover the mark.

Frames that fail ``validation.validate_frame`` (or cannot be decoded) are skipped and counted
per reason (``counters()``, /diagnostics at 1 Hz); nothing is published from them, and a skipped
frame is nobody's partner.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import Image

from planer_msgs.msg import (FeedSample, MachiningParameters, PhotometricFrame, SpindleSample, SurfaceProfile,
                             SurfaceQuality)
from planer_tools import contract
from planer_tools.node_main import run_node
from planer_tools.surface_stats import MIN_MARK_DEPTH_UM, has_own_trough
from planer_tools.ros_params import declare, knife_positions_problem

from . import marks as marks_mod
from .encoder_log import EncoderLog
from . import photometric as ph
from .lighting import AZIMUTHS_DEG, ZENITH_DEG, ps_azimuths_problem
from .registration import exposure_offset_mm, image_to_workpiece_mm, shift_from_counts
from .validation import REASONS, FrameInfo, validate_frame

# validate_frame's reasons, plus what only the node can see.
SKIP_REASONS = tuple(r for r in REASONS if r != "ok") + ("corrupt_data", "no_encoder_scale",
                                                         "reconstruction_failed")
ENCODINGS = {"mono8": np.dtype(np.uint8), "mono16": np.dtype(np.uint16)}
TWO_PI = 2.0 * math.pi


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


@dataclass
class _Frame:
    image: np.ndarray
    index: int
    light: int
    count: int
    px_per_mm: float
    exposure_s: float
    stamp: Time
    info: FrameInfo


class DpsPipelineNode(Node):
    def __init__(self, **kwargs):
        super().__init__("dps_pipeline", **kwargs)
        p = self._declare_parameters()
        self.p = p
        self.bottoms = marks_mod.knife_bottom_angles_from_counts(p["knife_positions_counts"])
        self.skipped = {r: 0 for r in SKIP_REASONS}
        self.last_skip = ""
        self.frames = 0
        self.pairs = 0
        self.profiles_published = 0
        self.qualities_published = 0
        self.albedo_sd = float("nan")
        self.albedo_triplets = 0
        self.process_s = 0.0       # time spent handling frames (decode, checks, pairs, profiles)
        self._recs = {}
        self._last = None          # last frame that passed its own checks: the next frame's partner
        self._before_last = None
        self._group = None         # ProfileStitcher of the pairs since the last profile
        self._group_pairs = 0
        self._group_stamp = None
        self._group_ppm = None
        self._feed = None
        self._spindle_rpm = None
        self._machining = None     # MachiningParameters of the latest ground-truth profile
        self._encoders = EncoderLog(p["history_samples"])

        self.profile_pub = self.create_publisher(SurfaceProfile, contract.MEASURED_PROFILE, contract.RESULTS)
        self.quality_pub = self.create_publisher(SurfaceQuality, contract.SURFACE_QUALITY, contract.RESULTS)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self.create_subscription(PhotometricFrame, contract.PHOTOMETRIC_FRAME, self._on_frame, contract.SENSOR_FRAMES)
        self.create_subscription(FeedSample, contract.FEED_SAMPLE, self._on_feed, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._on_spindle, contract.CONTROL_STREAM)
        self.create_subscription(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self._on_ground_truth,
                                 contract.LATCHED)
        self.create_timer(1.0, self._publish_diagnostics)

    # --- parameters ---
    def _declare_parameters(self) -> dict:
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        p = {
            "px_per_count": d("px_per_count", 0.0,
                              "encoder calibration [px/count] (0 = frame px_per_mm x mm_per_count)"),
            "mm_per_count": d("mm_per_count", 0.0, "feed encoder resolution [mm/count] (0 = from FeedSample)"),
            "zenith_deg": d("zenith_deg", ZENITH_DEG, "light zenith angle [deg]"),
            "azimuths_deg": d("azimuths_deg", list(AZIMUTHS_DEG), "azimuth of lights 0, 1(, 2) from image +x [deg]"),
            "k1": d("k1", -0.11749, "radial lens distortion, normalised coordinates (Appendix A, eq. 4.12)"),
            "knife_radius_mm": d("knife_radius_mm", 0.0, "knife radius for absolute heights [mm] (0 = unknown)"),
            "radius_from_ground_truth": d("radius_from_ground_truth", False,
                                          "with knife_radius_mm 0: use the ground truth's knife radii"),
            "rpm": d("rpm", 0.0, "spindle speed while cutting [rpm] (0 = ground truth, else SpindleSample)"),
            "feed_mm_s": d("feed_mm_s", 0.0, "cutting feed [mm/s] (0 = ground truth, else FeedSample)"),
            "knife_positions_counts": d("knife_positions_counts", [60, 560, 1060, 1560],
                                        "spindle encoder count at which each knife is lowest (0..1999)"),
            "cutterhead_offset_mm": d("cutterhead_offset_mm", 100.0,
                                      "table travel from the cut (cutterhead axis) to the camera axis [mm]"),
            "profile_every_pairs": d("profile_every_pairs", 4, "publish a stitched profile every N pairs"),
            "stitch_taper_mm": d("stitch_taper_mm", 2.0, "feathering of each pair's ends when stitching [mm]"),
            "width_px": d("width_px", 1292, "expected frame width [px]"),
            "height_px": d("height_px", 964, "expected frame height [px]"),
            "bits": d("bits", 12, "significant bits of mono16 frames (12-bit camera data)"),
            "saturation_fraction": d("saturation_fraction", 0.01, "largest tolerated fraction of full-scale pixels"),
            "trigger_latency_s": d("trigger_latency_s", 10e-6, "camera trigger latency [s] (deterministic)"),
            "history_samples": d("history_samples", 200000, "spindle/feed samples kept for knife attribution"),
        }
        if not 0 < p["zenith_deg"] < 90:
            raise ValueError(f"parameter zenith_deg = {p['zenith_deg']}: expected 0 < zenith < 90 deg")
        if problem := ps_azimuths_problem(p["azimuths_deg"]):
            raise ValueError(f"parameter azimuths_deg = {problem}")
        if problem := knife_positions_problem(p["knife_positions_counts"]):
            raise ValueError(problem)
        for name in ("px_per_count", "mm_per_count", "knife_radius_mm", "rpm", "feed_mm_s", "stitch_taper_mm"):
            if not (math.isfinite(p[name]) and p[name] >= 0):
                raise ValueError(f"parameter {name} = {p[name]}: expected >= 0 (0 = unknown/automatic)")
        if p["profile_every_pairs"] < 1:
            raise ValueError(f"parameter profile_every_pairs = {p['profile_every_pairs']}: expected >= 1")
        for name in ("width_px", "height_px"):
            if not 16 <= p[name] <= 8192:
                raise ValueError(f"parameter {name} = {p[name]}: expected 16..8192 px")
        if not p["rpm"] <= 6000.0:
            raise ValueError(f"parameter rpm = {p['rpm']}: expected 0 (unknown) or up to 6000 rpm")
        if not 8 < p["bits"] <= 16:
            raise ValueError(f"parameter bits = {p['bits']}: expected 9..16 (mono16 data bits)")
        if not 0 <= p["saturation_fraction"] < 1:
            raise ValueError(f"parameter saturation_fraction = {p['saturation_fraction']}: expected 0..1")
        if not 2 <= p["history_samples"] <= 10_000_000:
            raise ValueError(f"parameter history_samples = {p['history_samples']}: expected 2..10000000 "
                             "(200000 = 200 s at 1 kHz)")
        # physically sensible bounds: beyond them the value is a typo, and the pipeline would run on regardless
        for name, lo, hi, unit in (("k1", -1.0, 1.0, ""), ("trigger_latency_s", 0.0, 0.1, " s"),
                                   ("stitch_taper_mm", 0.0, 50.0, " mm"), ("cutterhead_offset_mm", 0.0, 5000.0, " mm")):
            if not (math.isfinite(p[name]) and lo <= p[name] <= hi):
                raise ValueError(f"parameter {name} = {p[name]}: expected {lo:g}..{hi:g}{unit}")
        return p

    # --- encoder and machine state ---
    def _on_feed(self, msg: FeedSample):
        self._feed = msg
        self._encoders.add_feed(msg.sample_index, msg.position_mm)

    def _on_spindle(self, msg: SpindleSample):
        if math.isfinite(msg.spindle_speed_rpm) and msg.spindle_speed_rpm > 0:
            self._spindle_rpm = float(msg.spindle_speed_rpm)
        self._encoders.add_spindle(msg.sample_index, msg.index_seen, msg.revolution, msg.angle_rad)

    def _on_ground_truth(self, msg: SurfaceProfile):
        if msg.source == SurfaceProfile.SOURCE_GROUND_TRUTH:
            self._machining = msg.params

    def _moving(self) -> bool:
        return self._feed is not None and abs(self._feed.speed_mm_s) > 1e-9

    def _mm_per_count(self) -> float | None:
        if self.p["mm_per_count"] > 0:
            return self.p["mm_per_count"]
        if self._feed is not None and self._feed.mm_per_count > 0:
            return float(self._feed.mm_per_count)
        return None

    def _px_per_count(self, px_per_mm: float) -> float | None:
        if self.p["px_per_count"] > 0:
            return self.p["px_per_count"]
        mm = self._mm_per_count()
        return None if mm is None or not px_per_mm > 0 else mm * px_per_mm

    def _cutting(self):
        """(knife count, radii or None, rpm or None, feed or None): parameters, then ground truth,
        then the live encoders."""
        m = self._machining
        count = int(m.knife_count) if m is not None and m.knife_count else len(self.p["knife_positions_counts"])
        radii = None
        if self.p["knife_radius_mm"] > 0:
            radii = [self.p["knife_radius_mm"]] * count
        elif self.p["radius_from_ground_truth"] and m is not None and len(m.knife_radii_mm):
            radii = [float(r) for r in m.knife_radii_mm]
        rpm = self.p["rpm"] or (m.spindle_speed_rpm if m is not None and m.spindle_speed_rpm > 0 else None) \
            or self._spindle_rpm
        feed = self.p["feed_mm_s"] or (m.feed_speed_mm_s if m is not None and m.feed_speed_mm_s > 0 else None) \
            or (self._feed.speed_mm_s if self._feed is not None and self._feed.speed_mm_s > 0 else None)
        return count, radii, rpm, feed

    # --- frames ---
    def _skip(self, reason: str, detail: str, index=None):
        self.skipped[reason] += 1
        where = "" if index is None else f"frame_index {index} "
        self.last_skip = f"{where}{reason}: {detail}"
        log = self.get_logger()
        if reason == "missing_partner":  # expected for the first frame of a run
            log.info(f"{where}not paired: {detail}", throttle_duration_sec=1.0)
        else:
            log.warning(f"{where}skipped ({reason}): {detail}", throttle_duration_sec=1.0)

    def _on_frame(self, msg: PhotometricFrame):
        t0 = time.perf_counter()
        try:
            self._handle_frame(msg)
        finally:
            self.process_s += time.perf_counter() - t0
            self.frames += 1  # counted once handled: counters() then include its outcome

    def _handle_frame(self, msg: PhotometricFrame):
        img, reason, detail = image_from_msg(msg.image)
        if img is None:
            self._skip(reason, detail, msg.frame_index)
            self._last = None
            return
        ppm = float(msg.px_per_mm)
        ppc = self._px_per_count(ppm)
        if ppc is None:
            self._skip("no_encoder_scale", "no px_per_count, mm_per_count or FeedSample yet; expected the "
                                           "encoder calibration", msg.frame_index)
            self._last = None
            return
        frame = _Frame(img, int(msg.frame_index), int(msg.light_index), int(msg.feed_encoder_count), ppm,
                       float(msg.exposure_s), msg.image.header.stamp,
                       FrameInfo.of(img, int(msg.light_index), int(msg.feed_encoder_count)))
        last = self._last
        partner = last if last is not None and frame.index == last.index + 1 else None
        check_args = dict(expected_shape=(self.p["height_px"], self.p["width_px"]),
                          bits=8 if img.dtype == np.uint8 else self.p["bits"],
                          n_lights=len(self.p["azimuths_deg"]), px_per_count=ppc,
                          saturation_fraction=self.p["saturation_fraction"], moving=self._moving())
        if partner is None:
            check = validate_frame(img, frame.light, frame.count, None, require_partner=False, **check_args)
            if check:
                self._skip("missing_partner", f"no frame_index {frame.index - 1} to pair with (first frame, or "
                                              "the one before was lost or skipped)", frame.index)
                self._before_last, self._last = None, frame
            else:
                self._skip(check.reason, check.detail, frame.index)
                self._last = None
            return
        check = validate_frame(img, frame.light, frame.count, partner.info, **check_args)
        if not check:
            self._skip(check.reason, check.detail, frame.index)
            self._last = None
            return
        before = self._before_last if self._before_last is not None \
            and self._before_last.index == partner.index - 1 else None
        self._before_last, self._last = partner, frame
        if {partner.light, frame.light} == {0, 1}:
            self._process_pair(partner, frame, ppc)
        if before is not None and {before.light, partner.light, frame.light} == {0, 1, 2}:
            self._albedo((before, partner, frame), ppc)

    def _reconstructor(self, px_per_mm: float) -> ph.Reconstructor:
        rec = self._recs.get(px_per_mm)
        if rec is None:
            cfg = ph.PSConfig(px_per_mm=px_per_mm, zenith_deg=self.p["zenith_deg"],
                              azimuths_deg=tuple(self.p["azimuths_deg"]), dist_coeffs=(self.p["k1"],))
            rec = ph.Reconstructor(cfg, (self.p["height_px"], self.p["width_px"]))
            self._recs = {px_per_mm: rec}
        return rec

    def _process_pair(self, a: _Frame, b: _Frame, px_per_count: float):
        f1, f2 = (a, b) if a.light == 0 else (b, a)  # image 1 is lit by light 0 (eq. 4.7)
        ppm = f1.px_per_mm
        shift = shift_from_counts(f2.count - f1.count, px_per_count)
        try:
            rec = self._reconstructor(ppm)
            res = rec.pair(f1.image, f2.image, shift, find_marks=False)
        except ph.PSError as exc:
            self._skip("reconstruction_failed", f"pair with frame_index {a.index}: {exc}", b.index)
            return
        self.pairs += 1
        speed = self._feed.speed_mm_s if self._feed is not None else 0.0
        table_mm = f1.count * px_per_count / ppm + exposure_offset_mm(speed, f1.exposure_s,
                                                                      self.p["trigger_latency_s"])
        xw = image_to_workpiece_mm(res.x_mm, table_mm, self.p["cutterhead_offset_mm"], rec.camera_matrix[0, 2], ppm)
        start, heights = float(xw[-1]), res.height_ps_um[::-1]  # image x runs along -x: reverse
        spacing = 1.0 / ppm
        if self._group is not None:
            gx, _ = self._group.profile()
            overlap = min(gx[-1], xw[0]) - max(gx[0], start)
            if self._group_ppm != ppm or overlap < 8 * spacing:
                self._flush()  # not joinable: publish what the group has, start a new one
        if self._group is None:
            self._group = ph.ProfileStitcher(spacing, self.p["stitch_taper_mm"])
            self._group_ppm = ppm
        self._group.add(start, heights)
        self._group_pairs += 1
        self._group_stamp = b.stamp
        if self._group_pairs >= self.p["profile_every_pairs"]:
            self._flush()

    def _albedo(self, frames, px_per_count: float):
        by_light = {f.light: f for f in frames}
        f0, f1, f2 = by_light[0], by_light[1], by_light[2]
        try:
            sd, _ = self._reconstructor(f0.px_per_mm).albedo_sd(
                f0.image, f1.image, f2.image, shift_from_counts(f1.count - f0.count, px_per_count),
                shift_from_counts(f2.count - f0.count, px_per_count))
        except ph.PSError as exc:
            self.get_logger().warning(f"albedo spread not computed: {exc}", throttle_duration_sec=5.0)
            return
        self.albedo_sd = sd
        self.albedo_triplets += 1

    # --- profiles ---
    def _attribute(self, vertex_mm):
        """(knife, revolution) per mark from the encoder log; knife -1 where it cannot tell."""
        n = len(vertex_mm)
        unknown = (np.full(n, -1, int), np.zeros(n, int))
        log = self._encoders.table_and_angle() if n else None
        if log is None:
            return unknown
        table, angle = log
        try:
            att = marks_mod.attribute_marks(vertex_mm, table, angle, self.bottoms)
        except ValueError as exc:
            self.get_logger().warning(f"knife attribution failed: {exc}", throttle_duration_sec=5.0)
            return unknown
        # attribute_marks counts turns from knife 0's first lowest point in the log; the log's
        # angles count from the index pulse, so the turn number is absolute.
        offset = math.ceil((angle[0] - self.bottoms[0]) / TWO_PI - 1e-12)
        rev = np.where(att.knife >= 0, np.maximum(att.revolution + offset, 0), 0)
        return att.knife.astype(int), rev.astype(int)

    def _flush(self):
        group, stamp, ppm = self._group, self._group_stamp, self._group_ppm
        self._group, self._group_pairs = None, 0
        if group is None:
            return
        x, z = group.profile()
        if x.size < 32:
            return
        count, radii, rpm, feed = self._cutting()
        pitch = feed / (count * rpm / 60.0) if feed and rpm else None
        radius = None
        if radii is not None:
            radius = radii[0] if len(set(radii)) == 1 else tuple(radii)
        cfg = ph.PSConfig(px_per_mm=ppm, zenith_deg=self.p["zenith_deg"], azimuths_deg=tuple(self.p["azimuths_deg"]),
                          radius_mm=radius, cut_feed_mm_s=feed, rpm=rpm, pitch_mm=pitch)
        marks0 = ph.detrended_marks(x, z, cfg)
        knife, rev = self._attribute(marks0.vertex_mm)
        m = ph.measure_profile(x, z, cfg, knife=knife if isinstance(radius, tuple) else None, marks=marks0)
        um = m.height_units == "um"
        params = MachiningParameters(knife_count=count, knife_radii_mm=list(radii or []),
                                     spindle_speed_rpm=float(rpm or 0.0), feed_speed_mm_s=float(feed or 0.0))
        profile = SurfaceProfile(source=SurfaceProfile.SOURCE_MEASURED, sample_spacing_mm=group.spacing_mm,
                                 start_position_mm=float(x[0]), heights=m.height.tolist(), normalised=not um,
                                 params=params)
        profile.header.stamp = stamp
        profile.header.frame_id = "workpiece"
        mk = m.marks
        # a mark of its own: the fitted lowest point is the mark's, and a trough as deep as
        # surface_stats.has_own_trough asks (on a normalised profile, any depth)
        own = (np.isclose(np.asarray(mk.x_mm), np.asarray(mk.vertex_mm), rtol=0, atol=1e-9)
               & has_own_trough(mk.left_height, mk.right_height, mk.bottom_height, MIN_MARK_DEPTH_UM if um else 0.0))
        visible = sorted({int(k) for k, o in zip(knife, own) if k >= 0 and o})
        quality = SurfaceQuality(header=profile.header, source=SurfaceProfile.SOURCE_MEASURED,
                                 mark_x_mm=mk.x_mm.tolist(), mark_width_mm=mk.width_mm.tolist(),
                                 mark_height_um=mk.height.tolist(), heights_normalised=not um,
                                 mark_knife=[int(k) for k in knife], mark_revolution=[int(r) for r in rev],
                                 desired_pitch_mm=float(pitch) if pitch else math.nan,
                                 width_sd_mm=float(m.width_sd_mm), rmax_um=float(m.rmax) if um else math.nan,
                                 visible_knives=visible, mark_left_mm=mk.left_mm.tolist(),
                                 mark_right_mm=mk.right_mm.tolist(),
                                 mark_bottom_um=np.where(own, np.asarray(mk.bottom_height, np.float64),
                                                         np.nan).tolist())
        self.profile_pub.publish(profile)
        self.profiles_published += 1
        self.quality_pub.publish(quality)
        self.qualities_published += 1

    # --- status ---
    def counters(self) -> dict:
        out = {"frames": self.frames, "pairs": self.pairs, "profiles_published": self.profiles_published,
               "qualities_published": self.qualities_published, "skipped": sum(self.skipped.values())}
        out.update({f"skipped_{r}": c for r, c in self.skipped.items()})
        out["albedo_triplets"] = self.albedo_triplets
        out["process_ms_mean"] = round(1e3 * self.process_s / self.frames, 2) if self.frames else 0.0
        return out

    def _publish_diagnostics(self):
        c = self.counters()
        bad = {r: n for r, n in self.skipped.items() if n}
        worry = any(r != "missing_partner" for r in bad) or bad.get("missing_partner", 0) > 1
        text = ", ".join(f"{r} {n}" for r, n in bad.items()) or "none"
        message = (f"{c['frames']} frames, {c['pairs']} pairs, {c['profiles_published']} profiles; "
                   f"skipped {c['skipped']}: {text}")
        if math.isfinite(self.albedo_sd):
            message += f"; albedo SD {self.albedo_sd:.4f}"
        values = [KeyValue(key=k, value=str(v)) for k, v in c.items()]
        values.append(KeyValue(key="albedo_sd", value=f"{self.albedo_sd:.5f}"))
        if self.last_skip:
            values.append(KeyValue(key="last_skip", value=self.last_skip))
        status = DiagnosticStatus(level=DiagnosticStatus.WARN if worry else DiagnosticStatus.OK,
                                  name="vision_ps: dps_pipeline", hardware_id="", message=message, values=values)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def main(argv=None) -> int:
    return run_node(DpsPipelineNode, argv)


if __name__ == "__main__":
    sys.exit(main())
