"""The camera's pair pipeline (thesis chapter 4) without ROS: frames and encoder samples in, profiles and marks out.

``PairPipeline`` is the one implementation of pairing, registration, reconstruction, placement on the
workpiece, stitching and knife attribution; ``pipeline_node.DpsPipelineNode`` is its ROS shell and the
in-process cutting scenarios (``planer_bringup.cutting.camera_measurement``) call ``measure_pair``.

* Pairing: a frame pairs with the frame before it (frame_index - 1) when their lights differ; frames
  failing ``validation.validate_frame`` are skipped and counted per reason, and are nobody's partner.
* Registration: image 2 is shifted by the feed-encoder counts between the triggers (eq. 4.14-4.15).
* Real lights: ``light_positions_mm`` (``near_light``) solves eq. 4.7 with each pixel's light direction;
  ``flat1``/``flat2`` (``flat_field``) divide each frame by its light's flat first.  Flats of another size, bit
  depth or set of lights are refused when the pipeline is made; a pair whose exposure is not the flats' is
  skipped as ``flat_mismatch``; near lights without flats: ``no_flats_warning``.
* Highlights: clipped pixels are masked out of the reconstruction (``photometric``); a frame or pair
  with too much of it in highlights is skipped as ``saturated``; the saturated fraction of every frame
  is kept (``saturated_fraction``, the window's largest ``saturated_fraction_max``) and carried into
  ``PairMeasurement`` and ``StitchedProfile``.
* Placement: workpiece x = table position at mid-exposure minus ``cutterhead_offset_mm`` minus the image
  x from the optical axis (``registration.image_to_workpiece_mm``); image x runs along -x.
* Stitching (stream): every ``profile_every_pairs`` pairs the pairs' profiles are joined
  (``ProfileStitcher``) and measured: heights in um when a knife radius is known (mark curvature,
  ``marks.height_scale``), else normalised.  Three frames under lights 0, 1, 2 give the composite-albedo
  spread (section 4.5).
* Knife attribution: a mark was cut when its workpiece x was under the cutterhead, i.e. when the table
  was at x (``marks.attribute_marks`` on the (table, spindle angle) log); knife -1 where the log does not
  cover the mark.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from planer_tools.surface_stats import MIN_MARK_DEPTH_UM, has_own_trough
from planer_tools.machine_facts import TWO_PI

from . import flat_field
from . import marks as marks_mod
from . import near_light
from . import photometric as ph
from .encoder_log import EncoderLog
from .pipeline_types import (SATURATED_WARN_FRACTION, Frame, Machining, PairMeasurement,  # noqa: F401
                             PipelineConfig, StitchedProfile)
from .registration import exposure_offset_mm, image_to_workpiece_mm, shift_from_counts
from .saturation import HighlightError
from .secondary_loop import marks_from_measurement
from .validation import REASONS, validate_frame

__all__ = ["Frame", "PipelineConfig", "Machining", "StitchedProfile", "PairMeasurement", "PairPipeline",
           "SKIP_REASONS"]

# validate_frame's reasons, plus what only the pipeline can see.
SKIP_REASONS = tuple(r for r in REASONS if r != "ok") + ("corrupt_data", "no_encoder_scale",
                                                         "reconstruction_failed", "flat_mismatch")
class PairPipeline:
    """Frames and encoder samples in (``add_frame``, ``on_feed``, ``on_spindle``), ``StitchedProfile`` out.

    ``on_skip(reason, detail, index)`` and ``on_warning(text)`` let a shell log what the pipeline drops.
    """

    def __init__(self, config: PipelineConfig, on_skip=None, on_warning=None):
        self.config = c = config
        self.on_skip, self.on_warning = on_skip, on_warning
        self.bottoms = marks_mod.knife_bottom_angles_from_counts(c.knife_positions_counts)
        self.skipped = {r: 0 for r in SKIP_REASONS}
        self.last_skip = ""
        self.frames = 0
        self.pairs = 0
        self.albedo_sd = float("nan")
        self.albedo_triplets = 0
        self.saturated_fraction = 0.0      # of the last frame checked
        self.saturated_fraction_max = 0.0  # largest since reset_saturation() (the node: per window)
        self.saturated_frames = 0          # frames with pixels at full scale
        self._group_sat = (0.0, 0.0)       # the stitch group's largest saturated and filled fractions
        self.process_s = 0.0       # time spent handling frames (decode, checks, pairs, profiles)
        self._recs = {}
        self._last = None          # last frame that passed its own checks: the next frame's partner
        self._before_last = None
        self._group = None         # ProfileStitcher of the pairs since the last profile
        self._group_pairs = 0
        self._group_stamp = None
        self._group_ppm = None
        self._feed = None          # (speed mm/s, mm per count) of the latest feed sample
        self._spindle_rpm = None
        self.machining: Machining | None = None
        self.encoders = EncoderLog(c.history_samples)
        self.geometry, self.flats = flat_field.configured_lights(c.light_positions_mm, c.zenith_deg, c.azimuths_deg,
                                                                 c.flat1, c.flat2, (c.height_px, c.width_px), c.bits)
        self.lights_warning = near_light.no_flats_warning(self.geometry, self.flats is not None)

    # --- encoder and machine state ---
    def on_feed(self, sample_index: int, position_mm: float, speed_mm_s: float, mm_per_count: float) -> None:
        self._feed = (float(speed_mm_s), float(mm_per_count))
        self.encoders.add_feed(sample_index, position_mm)

    def on_spindle(self, sample_index: int, index_seen: bool, revolution: int, angle_rad: float, rpm: float) -> None:
        if math.isfinite(rpm) and rpm > 0:
            self._spindle_rpm = float(rpm)
        self.encoders.add_spindle(sample_index, index_seen, revolution, angle_rad)

    def moving(self) -> bool:
        return self._feed is not None and abs(self._feed[0]) > 1e-9

    def feed_speed_mm_s(self) -> float:
        return self._feed[0] if self._feed is not None else 0.0

    def mm_per_count(self) -> float | None:
        if self.config.mm_per_count > 0:
            return self.config.mm_per_count
        if self._feed is not None and self._feed[1] > 0:
            return self._feed[1]
        return None

    def px_per_count(self, px_per_mm: float) -> float | None:
        if self.config.px_per_count > 0:
            return self.config.px_per_count
        mm = self.mm_per_count()
        return None if mm is None or not px_per_mm > 0 else mm * px_per_mm

    def cutting(self):
        """(knife count, radii or None, rpm or None, feed or None): parameters, then ground truth,
        then the live encoders."""
        c, m = self.config, self.machining
        count = int(m.knife_count) if m is not None and m.knife_count else len(c.knife_positions_counts)
        radii = None
        if c.knife_radius_mm > 0:
            radii = [c.knife_radius_mm] * count
        elif c.radius_from_ground_truth and m is not None and len(m.knife_radii_mm):
            radii = [float(r) for r in m.knife_radii_mm]
        rpm = c.rpm or (m.spindle_speed_rpm if m is not None and m.spindle_speed_rpm > 0 else None) \
            or self._spindle_rpm
        feed = c.feed_mm_s or (m.feed_speed_mm_s if m is not None and m.feed_speed_mm_s > 0 else None) \
            or (self._feed[0] if self._feed is not None and self._feed[0] > 0 else None)
        return count, radii, rpm, feed

    # --- the steps a pair goes through (shared by the stream and measure_pair) ---
    def reconstructor(self, px_per_mm: float, **cutting) -> ph.Reconstructor:
        """Reconstructor for frames at ``px_per_mm`` (cached: undistortion maps are made once);
        ``cutting``: radius_mm, cut_feed_mm_s, rpm, pitch_mm for marks scaled to um."""
        key = (px_per_mm, tuple(sorted(cutting.items())))
        rec = self._recs.get(key)
        if rec is None:
            c = self.config
            cfg = ph.PSConfig(px_per_mm=px_per_mm, zenith_deg=c.zenith_deg, azimuths_deg=tuple(c.azimuths_deg),
                              dist_coeffs=(c.k1,), **cutting)
            flats = None if self.flats is None else [f.mean_dn for f in self.flats]
            rec = near_light.make_reconstructor(cfg, (c.height_px, c.width_px), self.geometry, flats,
                                                max_untrusted_column_fraction=c.max_untrusted_column_fraction,
                                                max_masked_fraction=c.max_highlight_fraction)
            self._recs = {key: rec}
        return rec

    def table_mm(self, frame: Frame, px_per_count: float, speed_mm_s: float) -> float:
        """The encoder's table position at the frame's mid-exposure."""
        return frame.count * (px_per_count / frame.px_per_mm) + exposure_offset_mm(
            speed_mm_s, frame.exposure_s, self.config.trigger_latency_s)

    def to_workpiece(self, image_x_mm, table_mm: float, rec: ph.Reconstructor, px_per_mm: float):
        return image_to_workpiece_mm(image_x_mm, table_mm, self.config.cutterhead_offset_mm,
                                     rec.camera_matrix[0, 2], px_per_mm)

    def attribute(self, vertex_mm, table=None, angle=None):
        """(knife, revolution) per mark from the encoder log (``table``/``angle``: that log given, else the
        one recorded from ``on_feed``/``on_spindle``); knife -1 where it cannot tell.  Raises ValueError
        on an unusable log."""
        n = len(vertex_mm)
        unknown = (np.full(n, -1, int), np.zeros(n, int))
        if table is None:
            log = self.encoders.table_and_angle() if n else None
            if log is None:
                return unknown
            table, angle = log
        elif not n:
            return unknown
        knife, revolution, _ = marks_mod.attribute_marks(vertex_mm, table, angle, self.bottoms)
        # attribute_marks counts turns from knife 0's first lowest point in the log; the log's
        # angles count from the index pulse, so the turn number is absolute.
        offset = math.ceil((angle[0] - self.bottoms[0]) / TWO_PI - 1e-12)
        rev = np.where(knife >= 0, np.maximum(revolution + offset, 0), 0)
        return knife.astype(int), rev.astype(int)

    def full_dn(self, image) -> int:
        """Full scale of a frame: 255 for mono8, 2^bits - 1 for mono16."""
        return 255 if image.dtype == np.uint8 else (1 << self.config.bits) - 1

    def reset_saturation(self) -> None:
        self.saturated_fraction_max = 0.0

    @staticmethod
    def _ordered(a: Frame, b: Frame):
        return (a, b) if a.light == 0 else (b, a)  # image 1 is lit by light 0 (eq. 4.7)

    def measure_pair(self, a: Frame, b: Frame, px_per_count: float, speed_mm_s: float, radius_mm=None,
                     feed_mm_s=None, rpm=None, pitch_mm=None, table=None, angle=None) -> PairMeasurement:
        """One pair on its own: reconstructed, its marks found, scaled and attributed (``table``/``angle``:
        the encoder log; None: the recorded one)."""
        f1, f2 = self._ordered(a, b)
        rec = self.reconstructor(f1.px_per_mm, radius_mm=radius_mm, cut_feed_mm_s=feed_mm_s, rpm=rpm,
                                 pitch_mm=pitch_mm)
        res = rec.pair(f1.image, f2.image, shift_from_counts(f2.count - f1.count, px_per_count),
                       full_dn=self.full_dn(f1.image))
        table_mm = self.table_mm(f1, px_per_count, speed_mm_s)

        def to_workpiece(xi):
            return self.to_workpiece(xi, table_mm, rec, f1.px_per_mm)

        knife, rev = self.attribute(to_workpiece(res.marks.vertex_mm), table, angle)
        return PairMeasurement(res, table_mm, to_workpiece(res.x_mm),
                               marks_from_measurement(res.marks, knife, to_workpiece, rev))

    # --- the stream of frames ---
    def skip(self, reason: str, detail: str, index=None) -> None:
        self.skipped[reason] += 1
        where = "" if index is None else f"frame_index {index} "
        self.last_skip = f"{where}{reason}: {detail}"
        if self.on_skip is not None:
            self.on_skip(reason, detail, index)

    def drop_partner(self) -> None:
        """The next frame has no partner (this one could not be used)."""
        self._last = None

    def _warn(self, text: str) -> None:
        if self.on_warning is not None:
            self.on_warning(text)

    def add_frame(self, frame: Frame) -> list:
        """A decoded frame: checked, paired, reconstructed; returns the profiles it completed."""
        out = []
        ppc = self.px_per_count(frame.px_per_mm)
        if ppc is None:
            self.skip("no_encoder_scale", "no px_per_count, mm_per_count or FeedSample yet; expected the "
                                          "encoder calibration", frame.index)
            self._last = None
            return out
        c = self.config
        img = frame.image
        last = self._last
        partner = last if last is not None and frame.index == last.index + 1 else None
        check_args = dict(expected_shape=(c.height_px, c.width_px), bits=8 if img.dtype == np.uint8 else c.bits,
                          n_lights=len(c.azimuths_deg), px_per_count=ppc,
                          max_untrusted_column_fraction=c.max_untrusted_column_fraction,
                          max_highlight_fraction=c.max_highlight_fraction, moving=self.moving())
        if partner is None:
            check = validate_frame(img, frame.light, frame.count, None, require_partner=False, **check_args)
            self._saturation(check)
            if check:
                self.skip("missing_partner", f"no frame_index {frame.index - 1} to pair with (first frame, or "
                                             "the one before was lost or skipped)", frame.index)
                self._before_last, self._last = None, frame
            else:
                self.skip(check.reason, check.detail, frame.index)
                self._last = None
            return out
        check = validate_frame(img, frame.light, frame.count, partner.info, **check_args)
        self._saturation(check)
        if not check:
            self.skip(check.reason, check.detail, frame.index)
            self._last = None
            return out
        before = self._before_last if self._before_last is not None \
            and self._before_last.index == partner.index - 1 else None
        self._before_last, self._last = partner, frame
        if {partner.light, frame.light} == {0, 1}:
            self._stream_pair(partner, frame, ppc, out)
        if before is not None and {before.light, partner.light, frame.light} == {0, 1, 2}:
            self._albedo((before, partner, frame), ppc)
        return out

    def _saturation(self, check) -> None:
        if check.reason in ("ok", "saturated"):   # checked that far
            f = check.saturated_fraction
            self.saturated_fraction = f
            self.saturated_fraction_max = max(self.saturated_fraction_max, f)
            self.saturated_frames += f > 0

    def _stream_pair(self, a: Frame, b: Frame, px_per_count: float, out: list) -> None:
        f1, f2 = self._ordered(a, b)
        ppm = f1.px_per_mm
        shift = shift_from_counts(f2.count - f1.count, px_per_count)
        if problem := flat_field.frame_problem(self.flats, b.image, self.config.bits, b.exposure_s, self.geometry):
            self.skip("flat_mismatch", f"pair with frame_index {a.index}: {problem}", b.index)
            return
        try:
            rec = self.reconstructor(ppm)
            res = rec.pair(f1.image, f2.image, shift, find_marks=False, full_dn=self.full_dn(f1.image))
        except HighlightError as exc:
            self.skip("saturated", str(exc), b.index)
            return
        except ph.PSError as exc:
            self.skip("reconstruction_failed", f"pair with frame_index {a.index}: {exc}", b.index)
            return
        self.pairs += 1
        xw = self.to_workpiece(res.x_mm, self.table_mm(f1, px_per_count, self.feed_speed_mm_s()), rec, ppm)
        start, heights = float(xw[-1]), res.height_ps_um[::-1]  # image x runs along -x: reverse
        spacing = 1.0 / ppm
        if self._group is not None:
            gx, _ = self._group.profile()
            overlap = min(gx[-1], xw[0]) - max(gx[0], start)
            if self._group_ppm != ppm or overlap < 8 * spacing:
                self._emit(out)  # not joinable: the group so far is a profile, start a new one
        if self._group is None:
            self._group = ph.ProfileStitcher(spacing, self.config.stitch_taper_mm)
            self._group_ppm = ppm
        self._group.add(start, heights)
        self._group_sat = (max(self._group_sat[0], *res.saturated_fraction),
                           max(self._group_sat[1], res.filled_fraction))
        self._group_pairs += 1
        self._group_stamp = b.stamp
        if self._group_pairs >= self.config.profile_every_pairs:
            self._emit(out)

    def _albedo(self, frames, px_per_count: float) -> None:
        by_light = {f.light: f for f in frames}
        f0, f1, f2 = by_light[0], by_light[1], by_light[2]
        try:
            sd, _ = self.reconstructor(f0.px_per_mm).albedo_sd(
                f0.image, f1.image, f2.image, shift_from_counts(f1.count - f0.count, px_per_count),
                shift_from_counts(f2.count - f0.count, px_per_count))
        except ph.PSError as exc:
            self._warn(f"albedo spread not computed: {exc}")
            return
        self.albedo_sd = sd
        self.albedo_triplets += 1

    def _emit(self, out: list) -> None:
        profile = self.flush()
        if profile is not None:
            out.append(profile)

    def flush(self) -> StitchedProfile | None:
        """The pairs since the last profile, stitched and measured (None: too short or none)."""
        group, stamp, ppm, sat = self._group, self._group_stamp, self._group_ppm, self._group_sat
        self._group, self._group_pairs, self._group_sat = None, 0, (0.0, 0.0)
        if group is None:
            return None
        x, z = group.profile()
        if x.size < 32:
            return None
        count, radii, rpm, feed = self.cutting()
        pitch = feed / (count * rpm / 60.0) if feed and rpm else None
        radius = None
        if radii is not None:
            radius = radii[0] if len(set(radii)) == 1 else tuple(radii)
        c = self.config
        cfg = ph.PSConfig(px_per_mm=ppm, zenith_deg=c.zenith_deg, azimuths_deg=tuple(c.azimuths_deg),
                          radius_mm=radius, cut_feed_mm_s=feed, rpm=rpm, pitch_mm=pitch)
        marks0 = ph.detrended_marks(x, z, cfg)
        try:
            knife, rev = self.attribute(marks0.vertex_mm)
        except ValueError as exc:
            self._warn(f"knife attribution failed: {exc}")
            n = len(marks0)
            knife, rev = np.full(n, -1, int), np.zeros(n, int)
        m = ph.measure_profile(x, z, cfg, knife=knife if isinstance(radius, tuple) else None, marks=marks0)
        m = dataclasses.replace(m, marks=m.marks.with_knives(knife, rev))
        um = m.height_units == "um"
        mk = m.marks
        # a mark of its own: the fitted lowest point is the mark's, and a trough as deep as
        # surface_stats.has_own_trough asks (on a normalised profile, any depth)
        own = (np.isclose(np.asarray(mk.x_mm), np.asarray(mk.vertex_mm), rtol=0, atol=1e-9)
               & has_own_trough(mk.left_um, mk.right_um, mk.bottom_um, MIN_MARK_DEPTH_UM if um else 0.0))
        visible = sorted({int(k) for k, o in zip(knife, own) if k >= 0 and o})
        return StitchedProfile(x, group.spacing_mm, m, own, visible, count, radii, rpm, feed, pitch,
                               stamp, sat[0], sat[1])

    def counters(self) -> dict:
        return {"frames": self.frames, "pairs": self.pairs, "skipped": sum(self.skipped.values()),
                **{f"skipped_{r}": n for r, n in self.skipped.items()}, "albedo_triplets": self.albedo_triplets,
                "saturated_frames": self.saturated_frames,
                "process_ms_mean": round(1e3 * self.process_s / self.frames, 2) if self.frames else 0.0}
