"""Can a camera set-up take photometric pairs at a given feed speed?  The start-up check (thesis 4.6-4.6.2).

For a feed speed v and a set-up (frame rate f, exposure t_e or strobe t_s, rows read out, field of view
along the feed F over W columns, S_R = W / F px/mm):

* frame spacing l = v / f (eq. 4.14 between consecutive triggers), d = S_R l px (eq. 4.15);
* pair overlap: the columns of image 1 whose partner lies in image 2, W - d (``registration.overlap``); a
  pair needs at least ``MIN_COMMON_PX`` = 16 common columns (``validation.validate_frame``'s limit);
* stitching: successive pairs (every frame with 2 lights, every c-th with c >= 3 lights cycled, a stride
  of k = 1 or c frames) overlap by W - (k + 1) d columns; below 8 columns the workpiece is covered with gaps
  (reported, not refused: a single pair still measures its marks);
* motion blur: b = v t (t = strobe duration if strobed, else the exposure), in mm and S_R b px (section
  4.6.2); refused above ``BLUR_LIMIT_PITCH`` = 10 % of the mark pitch P (``pitch_mm``, default 2 mm, the
  pitch of the Table 8.7 runs).  Blur is a box of width b along the feed: on a train of circular-arc marks
  it leaves the widths (cusp to cusp, symmetric) but lowers the cusps by about b / P of the mark height
  (10 %: the tolerance the mark heights are held to) while the profile still correlates >= 0.999 with the
  sharp one (0.99 at b = P / 4);
* light: the signal scales with the light's duration (times the strobe's overdrive, the peak over the
  continuous light an LED driver allows for short pulses); reported relative to the 1 ms continuous default,
  with the gain that would restore the level (the shot/read noise model of ``camera_sim`` then sets the
  noise: fewer electrons, relatively more noise).

Sensor model: a CCD with fast dump of the rows outside the region of interest, frame time
T(R) = T_0 + R t_line + (N - R) t_dump.  The default is the Guppy PRO F-125's formula from Allied Vision's
Guppy PRO technical manual ("AOI frame rates": T_0 = 189.28 us, t_line = 33.19 us, t_dump = 5.03 us,
N = 978): 31.0 fps at 964 rows, 117.8 at 120, at most 193.6 (2 rows).  A set-up asking more than 1 / T(R) is
refused, naming the maximum, and the rows that would allow the rate.  Shortest exposure 35 us (Appendix
E); a strobe may be shorter, the shutter then stays open at least 35 us around it.  No ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .registration import overlap

__all__ = ["SensorTiming", "GUPPY_PRO_F125", "CameraSetup", "SetupCheck", "SetupError", "check_setup",
           "BLUR_LIMIT_PITCH", "DEFAULT_PITCH_MM", "MIN_COMMON_PX", "MIN_STITCH_PX", "REFERENCE_LIGHT_S"]

BLUR_LIMIT_PITCH = 0.1   # motion blur v t above this fraction of the mark pitch is refused (module docstring)
DEFAULT_PITCH_MM = 2.0   # mark pitch the blur is judged against unless told
MIN_COMMON_PX = 16        # common columns a pair needs (validation.validate_frame's min_overlap_px)
MIN_STITCH_PX = 8         # common columns successive pairs need to be stitched (pair_pipeline's 8 samples)
REFERENCE_LIGHT_S = 1e-3  # the default continuous 1 ms exposure the light level is compared with
MAX_GAIN_DB = 24.4        # Appendix E


class SetupError(ValueError):
    """A set-up that cannot work: one line with the numbers and what would."""


@dataclass(frozen=True)
class SensorTiming:
    """Frame time T(R) = overhead + R line + (rows_total - R) dump (a CCD with fast dump), in us."""

    name: str = "Guppy PRO F-125 (Sony ICX445 CCD)"
    overhead_us: float = 189.28
    line_us: float = 33.19
    dump_line_us: float = 5.03
    rows_total: int = 978         # vertical lines clocked per frame (964 active)
    rows_max: int = 964
    min_exposure_us: float = 35.0  # Appendix E

    def frame_time_us(self, rows: int) -> float:
        return self.overhead_us + rows * self.line_us + (self.rows_total - rows) * self.dump_line_us

    def max_fps(self, rows: int) -> float:
        return 1e6 / self.frame_time_us(rows)

    def rows_for_fps(self, fps: float) -> int:
        """The most rows that still allow ``fps`` (0: not even one row)."""
        budget_us = 1e6 / fps - self.overhead_us - self.rows_total * self.dump_line_us
        rows = int(math.floor(budget_us / (self.line_us - self.dump_line_us) + 1e-9))
        return max(0, min(rows, self.rows_max))


GUPPY_PRO_F125 = SensorTiming()


@dataclass(frozen=True)
class CameraSetup:
    """Frame rate, exposure, optional strobe, rows read out (ROI), field of view along the feed."""

    fps: float = 30.0
    exposure_us: float = 1000.0
    rows: int = 964
    strobe_us: float = 0.0          # 0: the light is on through the exposure; > 0: a pulse inside it
    strobe_overdrive: float = 1.0   # peak light of a strobe pulse over the continuous light
    width_px: int = 1292
    fov_mm: float = 52.0            # Appendix A, along the columns (the feed)
    lights: int = 2                 # lights cycled by frame order
    timing: SensorTiming = field(default_factory=SensorTiming)

    @property
    def px_per_mm(self) -> float:
        return self.width_px / self.fov_mm

    @property
    def light_us(self) -> float:
        """How long the surface is lit during a frame: the strobe pulse, else the exposure."""
        return self.strobe_us if self.strobe_us > 0 else self.exposure_us

    def problems(self) -> list[str]:
        """What is wrong with the set-up itself, whatever the speed."""
        t, out = self.timing, []
        checks = [("fps", self.fps), ("exposure_us", self.exposure_us), ("fov_mm", self.fov_mm),
                  ("strobe_overdrive", self.strobe_overdrive)]
        for name, v in checks:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                out.append(f"{name} {v!r}: expected a finite value > 0")
        if not (isinstance(self.rows, int) and 1 <= self.rows <= t.rows_max):
            out.append(f"rows {self.rows!r}: expected 1..{t.rows_max} ({t.name})")
        if not (math.isfinite(self.strobe_us) and self.strobe_us >= 0):
            out.append(f"strobe_us {self.strobe_us!r}: expected >= 0 (0: no strobe)")
        if out:
            return out
        if self.exposure_us < t.min_exposure_us:
            out.append(f"exposure {self.exposure_us:g} us: below the {t.min_exposure_us:g} us the {t.name} "
                       "allows; expected a longer exposure (a strobe pulse inside it may be shorter)")
        if self.strobe_us > self.exposure_us:
            out.append(f"strobe {self.strobe_us:g} us: longer than the {self.exposure_us:g} us exposure; expected "
                       "the pulse inside the exposure")
        top = t.max_fps(self.rows)
        if self.fps > top * (1 + 1e-9):
            rows = t.rows_for_fps(self.fps)
            hint = f"at most {rows} rows for {self.fps:g} fps" if rows else \
                f"no ROI reaches {self.fps:g} fps (at most {t.max_fps(1):.1f} fps)"
            out.append(f"{self.fps:g} fps at {self.rows} rows: above the {top:.1f} fps the {t.name} reaches "
                       f"(frame time {t.frame_time_us(self.rows):.0f} us, model T0 + R t_line + (N - R) t_dump); "
                       f"expected {hint}, or a faster camera")
        if self.exposure_us > 1e6 / self.fps:
            out.append(f"exposure {self.exposure_us:g} us: longer than the {1e6 / self.fps:.0f} us frame period at "
                       f"{self.fps:g} fps")
        return out


@dataclass(frozen=True)
class SetupCheck:
    """The numbers of ``check_setup``; ``problems`` empty when a pair can work."""

    speed_mm_s: float
    setup: CameraSetup
    spacing_mm: float          # l = v / f
    shift_px: float            # d = S_R l (eq. 4.15)
    frame_overlap: float       # fraction of the field two consecutive frames share (1 - l / F)
    common_px: int             # columns seen in both frames of a pair
    stitch_px: float           # columns successive pairs share (W - (k + 1) d, module docstring)
    blur_mm: float             # v t
    blur_px: float
    blur_limit_mm: float       # BLUR_LIMIT_PITCH x pitch
    pitch_mm: float            # the mark pitch the blur was judged against
    light_ratio: float         # light per frame over the 1 ms continuous reference
    gain_db_needed: float      # gain restoring the reference level (may exceed MAX_GAIN_DB)
    problems: tuple[str, ...]
    suggestions: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        s = self.setup
        light = (f"strobe {s.strobe_us:g} us x{s.strobe_overdrive:g}" if s.strobe_us
                 else f"exposure {s.exposure_us:g} us")
        gain = f"{self.gain_db_needed:.1f} dB gain for the 1 ms level" if self.gain_db_needed > 0 else "no gain needed"
        if self.gain_db_needed > MAX_GAIN_DB:
            gain += f" (beyond the camera's {MAX_GAIN_DB:g} dB: a brighter or overdriven light, or a darker image)"
        return (f"camera set-up at {self.speed_mm_s:g} mm/s: {s.fps:g} fps, {s.rows} rows (max "
                f"{s.timing.max_fps(s.rows):.1f} fps), {light}; frames {self.spacing_mm:.2f} mm apart (D = "
                f"{self.shift_px:.1f} px), overlap {100 * self.frame_overlap:.0f} % ({self.common_px} columns, "
                f"{self.common_px / s.px_per_mm / self.pitch_mm:.1f} marks of {self.pitch_mm:g} mm), "
                f"{self._stitch_words()}; blur {1e3 * self.blur_mm:.1f} um = "
                f"{self.blur_px:.2f} px (limit {1e3 * self.blur_limit_mm:.0f} um); "
                f"light x{self.light_ratio:.3g} of 1 ms, {gain}")

    def _stitch_words(self) -> str:
        if self.stitch_px >= MIN_STITCH_PX:
            return f"successive pairs share {self.stitch_px:.0f} columns"
        return (f"gaps between successive pairs ({self.setup.lights} lights cycled: "
                f"{max(0.0, -self.stitch_px):.0f} columns unseen, no stitched profile)")

    def raise_if_unworkable(self) -> "SetupCheck":
        if self.problems:
            more = f"; try {'; '.join(self.suggestions)}" if self.suggestions else ""
            raise SetupError("; ".join(self.problems) + more)
        return self


def check_setup(speed_mm_s: float, setup: CameraSetup, pitch_mm: float = DEFAULT_PITCH_MM) -> SetupCheck:
    """Frame spacing, overlap and blur of ``setup`` at ``speed_mm_s`` (blur judged against marks of
    ``pitch_mm``); problems and what would work."""
    if not (isinstance(pitch_mm, (int, float)) and math.isfinite(pitch_mm) and pitch_mm > 0):
        raise SetupError(f"mark pitch {pitch_mm!r} mm: expected a finite value > 0")
    if not (isinstance(speed_mm_s, (int, float)) and math.isfinite(speed_mm_s) and speed_mm_s >= 0):
        raise SetupError(f"feed speed {speed_mm_s!r} mm/s: expected a finite value >= 0")
    own = setup.problems()
    if own and any("expected a finite" in p or "expected 1.." in p or "expected >= 0" in p for p in own):
        raise SetupError("camera set-up: " + "; ".join(own))
    v, s, t = float(speed_mm_s), setup, setup.timing
    ppm, width = s.px_per_mm, s.width_px
    spacing = v / s.fps                                   # eq. 4.14 between consecutive triggers
    shift = ppm * spacing                                 # eq. 4.15
    common = overlap(width, shift)[1]                     # columns j with j + d inside image 2
    stride = 1 if s.lights <= 2 else s.lights             # frames between successive (0, 1) pairs
    stitch = width - (stride + 1) * shift
    blur_mm = v * s.light_us * 1e-6
    blur_px = ppm * blur_mm
    light = s.light_us * 1e-6 * (s.strobe_overdrive if s.strobe_us else 1.0) / REFERENCE_LIGHT_S
    gain_needed = max(0.0, -20.0 * math.log10(light))
    problems, hints = list(own), []
    if common < MIN_COMMON_PX:
        problems.append(f"frames {spacing:.1f} mm apart at {v:g} mm/s and {s.fps:g} fps: the {s.fov_mm:g} mm field "
                        f"leaves {common} common columns; expected >= {MIN_COMMON_PX} for a pair")
    blur_limit_mm = BLUR_LIMIT_PITCH * pitch_mm
    if blur_mm > blur_limit_mm:
        problems.append(f"motion blur {1e3 * blur_mm:.0f} um = {blur_px:.1f} px ({s.light_us:g} us at {v:g} mm/s); "
                        f"expected <= {1e3 * blur_limit_mm:.0f} um ({100 * BLUR_LIMIT_PITCH:g} % of the "
                        f"{pitch_mm:g} mm mark pitch)")
    if v > 0 and common < MIN_COMMON_PX:
        need_fps = v * ppm / (width - MIN_COMMON_PX)
        rows = t.rows_for_fps(need_fps)
        hints.append(f">= {need_fps:.0f} fps (half-field overlap at {2 * v / s.fov_mm:.0f} fps)"
                     + (f", possible with <= {rows} rows" if rows else f", beyond the {t.name} at any ROI"))
    if v > 0 and blur_mm > blur_limit_mm:
        longest_us = blur_limit_mm / v * 1e6
        hints.append(f"a strobe or exposure <= {longest_us:.0f} us")
    return SetupCheck(v, s, spacing, shift, 1.0 - spacing / s.fov_mm, common, stitch, blur_mm, blur_px,
                      blur_limit_mm, float(pitch_mm), light, gain_needed, tuple(problems), tuple(hints))


# Named set-ups of the Guppy PRO F-125 (rates within its T(R) above), for the camera-choosing study
# (``speed_study``) and the benchmark.  A strobe is an LED pulse with the overdrive its driver allows.
NAMED_SETUPS: dict[str, CameraSetup] = {
    # the thesis' camera as delivered: full frame at its 30 fps, 1 ms continuous light
    "thesis-30fps": CameraSetup(),
    # full frame, 20 us strobe at 10x overdrive inside a 100 us exposure: blur frozen, frame rate unchanged
    "30fps-strobe20": CameraSetup(exposure_us=100.0, strobe_us=20.0, strobe_overdrive=10.0),
    # 128 rows read out (5.2 mm across the feed) for 110 fps, the same strobe
    "roi128-110fps": CameraSetup(fps=110.0, exposure_us=100.0, rows=128, strobe_us=20.0, strobe_overdrive=10.0),
    # 72 rows (2.9 mm) for 140 fps, 20x overdrive: pairs still stitch at 3.3 m/s with two lights
    "roi72-140fps": CameraSetup(fps=140.0, exposure_us=100.0, rows=72, strobe_us=20.0, strobe_overdrive=20.0),
}
