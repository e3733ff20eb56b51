"""The planer of the cutting scenarios: spindle, controller and feed table in lock-step, cutting workpieces.

``CuttingMachine`` steps the simulated machine (``plant_sim.machine``, rig preset) at its 10 kHz integration
rate, ten steps per 1 kHz control period with the controller's answer held over them; a cut records the
ground-truth surface the knives leave (``SurfaceRecorder``, ECAT, chapter 3) from the cutterhead's vertical and
horizontal motion and the table's position at every one of those steps, the encoder log the camera's knife
attribution uses and the true cutterhead trajectory (``CutRecord``).  This is the one in-process run that does
not go through ``DriverCore`` (docs/architecture.md says why).  The cutterheads are Tables 8.6 and 8.7's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planer_tools import thesis_reference
from planer_tools.progress import phase, say

from spindle_control.controller import SpindleController
from spindle_control.controller_io import Sample
from spindle_control.reference import RunoutReference
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV, TWO_PI
from .scenarios import _split, preset_controller_config

__all__ = ["Cutterhead", "TABLE_8_7_CUTTERHEAD", "TABLE_8_6_CUTTERHEAD", "CuttingMachine", "CutRecord",
           "imbalance_at_knife", "FEED_MM_PER_COUNT", "SETTLE_S", "SETTLE_REVS"]

FEED_MM_PER_COUNT = 0.01          # plant_sim.feed_table: the feed-table encoder
SETTLE_S, SETTLE_REVS = 1.5, 50   # as scenarios: the learning's time constant is 10 revolutions
STEPS = 10                        # machine steps per 1 ms control period: the rig's 10 kHz integration rate


@dataclass(frozen=True)
class Cutterhead:
    """Knives: static run-out [um, + = proud = larger radius] and lowest-point encoder count."""

    name: str
    runout_um: tuple
    knife_counts: tuple
    radius_mm: float = 60.0       # 120 mm diameter (sections 8.3, 8.4)
    reference_knife: int = 0

    @property
    def knives(self) -> int:
        return len(self.runout_um)

    @property
    def radii_mm(self) -> tuple:
        return tuple(self.radius_mm + e * 1e-3 for e in self.runout_um)

    @property
    def bottom_angles_rad(self) -> np.ndarray:
        return TWO_PI * np.asarray(self.knife_counts, np.float64) / ENCODER_COUNTS_PER_REV


def _thesis_cutterhead(name: str, key: str) -> Cutterhead:
    t = thesis_reference.table(key)
    return Cutterhead(name, tuple(float(e) for e in t["runouts_um"]), tuple(int(c) for c in t["knife_counts"]))


TABLE_8_7_CUTTERHEAD = _thesis_cutterhead("Table 8.7 four-knife", "table_8_7_four_knife")
TABLE_8_6_CUTTERHEAD = _thesis_cutterhead("Table 8.6 two-knife", "table_8_6_two_knife")


def _say(progress: bool, text: str) -> None:
    """A one-off progress line (``planer_tools.progress``: above a live bar on a terminal)."""
    say(text, progress)


def imbalance_at_knife(head: Cutterhead, knife: int, moment_g_mm: float, radius_mm: float = 35.0):
    """A mass "at the same angular position as knife k" (section 8.4): mounted at the knife, it
    points straight down when the knife is lowest, i.e. up (``ImbalanceMass.angle_rad``) half a
    turn later; its force then pushes the cutterhead down under that knife (below resonance)."""
    from plant_sim.imbalance import ImbalanceMass
    angle = (float(head.bottom_angles_rad[knife]) + math.pi) % TWO_PI
    return [ImbalanceMass(moment_g_mm / radius_mm, radius_mm, angle)]


@dataclass
class CutRecord:
    """One cut: the ground-truth profile, the encoder log and the ground-truth trajectory."""

    profile: object                 # plant_sim.surface_recorder.CutProfile
    table_mm: np.ndarray            # feed-table encoder position, every control period
    angle_rad: np.ndarray           # spindle encoder angle, unwrapped (count centre), same instants
    true_time_s: np.ndarray         # plant-rate ground truth (for the true dynamic run-out)
    true_angle_rad: np.ndarray      # unwrapped
    true_vertical_um: np.ndarray
    rpm: float
    feed_mm_s: float
    head: Cutterhead
    reference: RunoutReference | None
    reference_reach_um: float | None = None    # the controller's front-bearing reach the reference was placed in

    @property
    def pitch_mm(self) -> float:
        return self.feed_mm_s / (self.head.knives * self.rpm / 60.0)     # eq. 3.1

    @property
    def x_offset_mm(self) -> float:
        """Surface (ECAT) x -> workpiece x."""
        return float(self.profile.start_position_mm - self.profile.surface.x_mm[0])

    def profile_xy(self):
        p = self.profile
        return p.start_position_mm + p.spacing_mm * np.arange(p.heights_um.size), p.heights_um

    def passes(self):
        from vision_ps.secondary_loop import pass_schedule
        return pass_schedule(self.table_mm, self.angle_rad, self.head.bottom_angles_rad)

    def true_dynamic_runout_um(self, lo_mm: float, hi_mm: float) -> tuple:
        """Mean over the passes in [lo, hi) of each knife's effective run-out relative to the reference
        knife: (R_k - R_ref) - (y(t_k) - y(t_ref)), y = cutterhead height when the knife is lowest."""
        head = self.head
        passes = self.passes().select(lo_mm, hi_mm)
        # the angle where each pass is lowest -> true time (the true angle runs with the encoder's)
        th_enc = np.interp(passes.x_mm, self.table_mm, self.angle_rad)
        y = np.interp(th_enc, self.true_angle_rad, self.true_vertical_um)
        r = np.asarray(head.radii_mm) * 1e3
        out = []
        rev_ref = {int(rv): yy for k, rv, yy in zip(passes.knife, passes.revolution, y) if k == head.reference_knife}
        for k in range(head.knives):
            vals = [r[k] - r[head.reference_knife] - (yy - rev_ref[int(rv)])
                    for kk, rv, yy in zip(passes.knife, passes.revolution, y) if kk == k and int(rv) in rev_ref]
            out.append(float(np.mean(vals)) if vals else math.nan)
        return tuple(out)


class CuttingMachine:
    """The planer: spindle + controller + feed table, lock-step, cutting workpieces."""

    def __init__(self, head: Cutterhead, rpm: float, feed_mm_s: float, seed: int = 0, model=None,
                 preset: str = "rig", imbalance=None, progress: bool = False, config=None):
        from plant_sim.feed_table import FeedTableConfig
        from plant_sim.machine import PHYSICAL_PRESETS, SimulatedSpindle, SpindleConfig
        self.head, self.rpm, self.feed_mm_s, self.seed = head, float(rpm), float(feed_mm_s), int(seed)
        self.preset, self.progress = preset, progress
        self.steps = STEPS if preset in PHYSICAL_PRESETS else 1     # appendix-b: a 1 kHz discrete model
        kw = {"control_period_s": 1e-3 / STEPS, "integration_step_s": 1e-3 / STEPS} if self.steps > 1 else {}
        self.machine = SimulatedSpindle(SpindleConfig(
            preset=preset, rpm=rpm, knife_count=head.knives, knife_angles_counts=tuple(head.knife_counts),
            knife_radii_mm=tuple(head.radii_mm), feed=FeedTableConfig(max_speed_mm_s=max(500.0, min(
                1670.0, 1.25 * feed_mm_s))), **kw), seed=seed)
        self._reading, self._sub = self.machine.last_reading, (None, None)
        if imbalance:
            self.machine.set_added_imbalance(imbalance)
        self.controller = None
        if model is not None:
            m, grey = _split(model)
            cfg = config if config is not None else preset_controller_config(preset, knife_count=head.knives)
            self.controller = SpindleController(cfg, m, grey)
            self.controller.prepare_speed(rpm)
        self.compensating = False
        self.reference: RunoutReference | None = None

    # --- lock-step: the controller answers each sample, the machine steps STEPS times at that voltage ----
    def _periods(self, periods: int, recorder=None, log=None, truth=None, bar=None):
        """``periods`` control periods; with ``recorder`` until it returns a profile (returned)."""
        ctl = self.controller if self.compensating else None
        step, steps, profile, ran = self.machine.step, self.steps, None, 0
        every = max(1, periods // 200) if bar is not None and bar.live else 0
        r, (sub_a, sub_b) = self._reading, self._sub
        for k in range(periods):
            if ctl is not None:          # the probes of the sub-steps of the period r closes (oversampling)
                cmd = ctl.update(Sample(r.sample_index // steps, r.encoder_count, r.index_seen, r.eddy_a_um,
                                        r.eddy_b_um, r.rpm, r.time_s, None, sub_a, sub_b))
                vb, vd = cmd.voltage_b_v, cmd.voltage_d_v
            else:
                vb = vd = 0.0
            if steps > 1:
                sub_a, sub_b = [0.0] * steps, [0.0] * steps
            for i in range(steps):
                r = step(vb, vd)
                if steps > 1:
                    sub_a[i], sub_b[i] = r.eddy_a_um, r.eddy_b_um
                if truth is not None:
                    truth.append((r.time_s, r.revolution * TWO_PI + r.true_angle_rad, r.cutterhead_vertical_um))
                if recorder is not None:
                    p = recorder.add(r.time_s, r.true_angle_rad, r.cutterhead_vertical_um,
                                     r.cutterhead_horizontal_um, r.feed_position_mm, r.feed_speed_mm_s)
                    if p is not None and profile is None:
                        profile = p
            ran = k + 1
            if every and ran % every == 0:
                bar.set(ran)
            if log is not None and r.index_seen:
                log.append((r.feed_position_count * FEED_MM_PER_COUNT,
                            r.revolution * TWO_PI + (r.encoder_count + 0.5) * TWO_PI / ENCODER_COUNTS_PER_REV))
            if profile is not None:
                break
        self._reading, self._sub = r, (sub_a, sub_b)
        if bar is not None:
            bar.set(ran)
        return profile

    def periods_per_rev(self) -> float:
        return 60.0 / self.rpm / 1e-3

    def run_seconds(self, seconds: float) -> None:
        self._periods(int(round(seconds / 1e-3)))

    def compensate(self, reference: RunoutReference | None) -> None:
        """Switch the compensation on with ``reference`` (None: passive spindle, 0 V)."""
        if reference is None:
            self.compensating = False
            self.reference = None
            return
        if self.controller is None:
            raise RuntimeError("compensation needs a plant model (identify first)")
        if not self.compensating:
            self.compensating = True
            self._periods(5)
        self.controller.set_reference(reference)
        self.reference = reference

    def settle(self, label: str = "") -> None:
        """At least 1.5 s and 50 revolutions (as ``scenarios``) with the controller on; 0.3 s passive."""
        if self.compensating:
            periods = int(math.ceil(max(SETTLE_S / 1e-3, SETTLE_REVS * self.periods_per_rev())))
        else:
            periods = 300
        with phase(f"{label}, settling", periods, self.progress) as bar:
            self._periods(periods, bar=bar)

    def cut(self, revs: int, label: str = "") -> CutRecord:
        """Feed a workpiece through: ``revs`` revolutions of ground-truth surface and the encoder log."""
        from plant_sim.surface_recorder import SurfaceRecorder
        self.machine.set_feed_speed(self.feed_mm_s)
        self._periods(int(math.ceil(self.machine.feed_table.ramp_time_s / 1e-3)) + 5)
        rec = SurfaceRecorder(self.head.radii_mm, self.head.knife_counts, self.rpm, self.feed_mm_s,
                              revs_per_profile=revs)
        log, truth = [], []
        limit = int(math.ceil((revs + 4) * self.periods_per_rev())) + 10
        with phase(f"{label}, cutting {revs} revolutions at {self.feed_mm_s:g} mm/s", limit, self.progress) as bar:
            profile = self._periods(limit, rec, log, truth, bar)
        if profile is None:
            raise RuntimeError("the surface recorder returned no profile")
        self.machine.set_feed_speed(0.0)
        lg = np.asarray(log)
        tr = np.asarray(truth)
        reach = self.controller.reach_um() if (self.reference is not None and self.controller) else None
        return CutRecord(profile, lg[:, 0], lg[:, 1], tr[:, 0], tr[:, 1], tr[:, 2], self.rpm, self.feed_mm_s,
                         self.head, self.reference, reach)
