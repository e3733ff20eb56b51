"""The simulated machine as a hardware interface: what ``spindle_plant`` hosts by default.

``SimulatedSpindle`` (piezo, spindle dynamics, probes, encoder, feed table) behind ``read``/``write``:
``write`` steps the machine one control period (``simulated``: lock-step allowed).  Beyond what a rig
gives it keeps ground truth the way no rig can:

* ``probe_oversampling`` N > 1: the probe readings at the end of each N-th part of the period, picked
  from the machine's integration sub-steps (``eddy_*_sub_um``); the envelope sees every sub-step
  (``probe_peak_um``);
* ``truth_log_path``: the last ``truth_log_s`` of cutterhead position, true angle and applied voltage at
  the integration sub-steps (``truth_log.TruthLog``), written as .npz at ``close`` with the driver's
  counters; in-process runs take the same rows over a window (``keep_truth``);
* ``surface_revs`` > 0: the workpiece cut by ECAT (section 3.5) every ``surface_revs`` revolutions,
  handed to ``on_profile(profile, time_s)``; in real time the cut runs in a worker process (a cut takes
  ~6 ms of numpy/Python, which in a thread starves the loop of the GIL).

Feed table and workpiece live here, not in another node: on the rig both encoders are latched by the
same acquisition card at the same instant, and cutting needs the cutterhead trajectory and the table
position on one time base.
"""
from __future__ import annotations

import array
import math
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from planer_tools.machine_facts import TABLE_8_7_KNIFE_COUNTS, knife_positions_problem

from .feed_table import FeedTableConfig
from .hardware_interface import DriverParameterError, FeedReading, HardwareInterface, SensorReading
from .imbalance import ImbalanceMass
from .machine import SimulatedSpindle, SpindleConfig
from .spindle_dynamics import PlantConfigError
from .surface_recorder import SurfaceRecorder
from .truth_log import TruthLog

__all__ = ["SimulatorInterface"]


def _cut_block(block):
    """Worker-process entry: cut one recorded block (module-level so it pickles)."""
    return block.cut()


def _f(default, description, **limits):
    return (default, description, limits)


class SimulatorInterface(HardwareInterface):
    """``SimulatedSpindle`` as a hardware interface (module docstring)."""

    simulated = True
    parameters = {
        "preset": _f("rig", "plant model: 'rig' (physical, 10 kHz), 'appendix-b' (identified, 1 kHz) or "
                     "'family' (a rig-like machine drawn from plant_seed, 10 kHz)"),
        "plant_seed": _f(0, "draws the family plant (used with preset 'family'): same plant_seed => same "
                         "machine, whatever the noise seed"),
        "probe_oversampling": _f(0, "probe readings per period published in eddy_a_sub_um/eddy_b_sub_um; 0 = one "
                                 "per integration sub-step (10 for rig and family at 1 kHz, none at 10 kHz and "
                                 "for appendix-b); 1 = none (empty arrays)"),
        "hold": _f("zoh", "the driver's set-point hold over the period: 'zoh' (held) or 'linear' (ramped from "
                   "the previous set-point to the new one at the integration step, reached at the period's end; "
                   "rig and family); the controller learns it from its sweep"),
        "rpm": _f(3000.0, "spindle speed [rpm], 600..6000"),
        "knife_radii_mm": _f([60.0, 59.988, 59.998, 60.001], "cutting radius per knife [mm]"),
        "knife_positions_counts": _f(list(TABLE_8_7_KNIFE_COUNTS),
                                     "encoder count at which each knife is lowest (0..1999)"),
        "imbalance_mass_g": _f(0.0, "added imbalance mass [g] (0 = none), at most 500", float_range=(0.0, 500.0)),
        "imbalance_radius_mm": _f(35.0, "radius of the added mass [mm], > 0"),
        "imbalance_angle_rad": _f(0.0, "spindle angle of the added mass [rad]"),
        "residual_imbalance": _f(True, "include the rig's residual imbalance (Table 6.2)"),
        "cutting_forces": _f(False, "impulsive cutting force per knife engagement"),
        "feed_speed_mm_s": _f(200.0, "feed speed [mm/s]", float_range=(0.0, 1670.0)),
        "feed_max_mm_s": _f(500.0, "feed table speed limit [mm/s] (rig 500, up to 1670)"),
        "seed": _f(0, "noise seed; same seed => bit-identical lock-step runs"),
        "truth_log_path": _f("", "write the last truth_log_s of ground truth and the deadline counters as .npz "
                             "here at shutdown ('' = off)"),
        "truth_log_s": _f(60.0, "seconds of ground truth the truth log keeps", float_range=(0.01, 600.0)),
        "surface_revs": _f(3, "revolutions per ground-truth profile (0 = off)"),
        "surface_spacing_mm": _f(0.01, "ground-truth profile spacing [mm], 0.001..0.1", float_range=(0.001, 0.1)),
    }

    def __init__(self, machine: SimulatedSpindle, *, probe_oversampling: int = 1, truth_log_path: str = "",
                 truth_log_s: float = 60.0, recorder: SurfaceRecorder | None = None, realtime: bool = False):
        self.machine = machine
        self.period_s = machine.config.control_period_s
        self.voltage_limit_v = machine.piezo.config.voltage_limit_v
        rows = machine.truth_substeps
        self.probe_oversampling = probe_oversampling
        self._probe_rows = None          # the machine's probe readings at every sub-step of the last period
        self._sub = ((), ())             # what the next reading carries
        if probe_oversampling > 1:
            self._probe_rows = np.zeros((rows, 2))
            every = rows // probe_oversampling
            self._probe_pick = slice(every - 1, None, every)   # ..., the period end last
        self.truth_log_path = truth_log_path
        self.truth = None                # rows at the integration sub-steps (rig: 0.1 ms) between the samples
        self._truth_rows = np.zeros((rows, 2))
        if truth_log_path:
            self.keep_truth(truth_log_s)
        self.recorder = recorder
        self.on_profile = None           # on_profile(profile, time_s): each cut profile
        self.on_cut_failed = None        # on_cut_failed(message): a cut that failed in the worker
        self._cutter = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) \
            if realtime and recorder is not None else None
        self._peak = None

    @classmethod
    def from_parameters(cls, values: dict, *, period_s: float, realtime: bool) -> "SimulatorInterface":
        p = values
        machine = SimulatedSpindle(cls._config(p, period_s), seed=p["seed"])
        n = cls._probe_oversampling(machine, p["probe_oversampling"], p["preset"])
        machine.set_feed_speed(p["feed_speed_mm_s"])
        for name in ("surface_spacing_mm",):
            if not p[name] > 0:
                raise DriverParameterError(f"parameter {name} = {p[name]}: expected > 0")
        if p["surface_revs"] < 0:
            raise DriverParameterError(f"parameter surface_revs = {p['surface_revs']}: expected >= 0")
        recorder = None
        if p["surface_revs"] > 0:
            recorder = SurfaceRecorder(p["knife_radii_mm"], p["knife_positions_counts"], p["rpm"],
                                       p["feed_speed_mm_s"], revs_per_profile=p["surface_revs"],
                                       spacing_mm=p["surface_spacing_mm"])
        return cls(machine, probe_oversampling=n, truth_log_path=p["truth_log_path"], truth_log_s=p["truth_log_s"],
                   recorder=recorder, realtime=realtime)

    @staticmethod
    def _probe_oversampling(machine, n: int, preset: str) -> int:
        rows = machine.truth_substeps
        if n == 0:
            return rows
        allowed = [k for k in range(1, rows + 1) if rows % k == 0]
        if n not in allowed:
            if preset == "appendix-b":
                why = "preset 'appendix-b' steps once per period"
            elif rows == 1:
                why = "at this control rate a period is a single integration sub-step"
            else:
                why = f"it must divide the {rows} integration sub-steps per period"
            raise DriverParameterError(f"parameter probe_oversampling = {n}: expected 0 (all sub-steps) or one "
                                          f"of {allowed} ({why})")
        return n

    @staticmethod
    def _config(p, period_s: float) -> SpindleConfig:
        bad_radii = [r for r in p["knife_radii_mm"] if not (math.isfinite(r) and 10.0 <= r <= 500.0)]
        if bad_radii:
            raise DriverParameterError(f"parameter knife_radii_mm has {bad_radii[0]!r}: expected radii of "
                                          "10..500 mm")
        if problem := knife_positions_problem(p["knife_positions_counts"]):
            raise DriverParameterError(problem)
        if len(p["knife_positions_counts"]) != len(p["knife_radii_mm"]):
            raise DriverParameterError(
                f"parameter knife_positions_counts has {len(p['knife_positions_counts'])} entries: expected one "
                f"per knife ({len(p['knife_radii_mm'])} radii in knife_radii_mm)")
        try:
            added = ()
            if p["imbalance_mass_g"] != 0.0:
                added = (ImbalanceMass(p["imbalance_mass_g"], p["imbalance_radius_mm"], p["imbalance_angle_rad"]),)
            elif not p["imbalance_radius_mm"] > 0:
                raise DriverParameterError(
                    f"parameter imbalance_radius_mm = {p['imbalance_radius_mm']}: expected > 0 mm")
            kwargs = {} if p["residual_imbalance"] else {"residual": None}
            return SpindleConfig(
                preset=p["preset"], rpm=p["rpm"], control_period_s=period_s,
                knife_count=len(p["knife_radii_mm"]), knife_radii_mm=tuple(p["knife_radii_mm"]),
                knife_angles_counts=tuple(p["knife_positions_counts"]), added_imbalance=added,
                cutting_enabled=p["cutting_forces"], feed=FeedTableConfig(max_speed_mm_s=p["feed_max_mm_s"]),
                plant_seed=p["plant_seed"], hold=p["hold"], **kwargs)
        except PlantConfigError as exc:
            raise DriverParameterError(f"bad plant parameters: {exc}") from None

    # --- the interface ---
    def read(self) -> SensorReading:
        r = self.machine.last_reading
        feed = FeedReading(r.feed_position_count, r.feed_position_mm, r.feed_speed_mm_s,
                           self.machine.config.feed.mm_per_count)
        return SensorReading(r.time_s, r.encoder_count, r.revolution, r.index_seen, r.angle_rad, r.eddy_a_um,
                             r.eddy_b_um, r.rpm, r.applied_voltage_b_v, r.applied_voltage_d_v, self._sub[0],
                             self._sub[1], feed, self._peak, r.clamped_count, r.nonfinite_count)

    def write(self, voltage_b_v: float, voltage_d_v: float) -> None:
        """One control period of the machine at these voltages; truth log, sub-period probes, the cut."""
        machine, probes = self.machine, self._probe_rows
        prev = machine.last_reading
        if self.truth is None:
            r = machine.step(voltage_b_v, voltage_d_v) if probes is None else \
                machine.step(voltage_b_v, voltage_d_v, probes=probes)
        else:
            r = machine.step(voltage_b_v, voltage_d_v, self._truth_rows, probes)
            rows = self._truth_rows.shape[0]
            self.truth.add(prev.sample_index, prev.time_s, self.period_s / rows, prev.revolution, self._truth_rows,
                           0.5 * (r.applied_voltage_d_v - r.applied_voltage_b_v))
        if probes is not None:
            pick = probes[self._probe_pick]
            self._sub = (array.array("d", pick[:, 0].tobytes()), array.array("d", pick[:, 1].tobytes()))
            self._peak = float(np.abs(probes).max())
        if self.recorder is not None:
            block = self.recorder.add_deferred(r.time_s, r.true_angle_rad, r.cutterhead_vertical_um,
                                               r.cutterhead_horizontal_um, r.feed_position_mm, r.feed_speed_mm_s)
            if block is not None:
                if self._cutter is None:        # lock-step: simulated time waits, cut here
                    self._deliver(block.cut(), r.time_s)
                else:                           # real time: a cut takes ms, keep it off the loop
                    future = self._cutter.submit(_cut_block, block)
                    future.add_done_callback(lambda f, t=r.time_s: self._cut_done(f, t))

    def close(self, counters: dict) -> None:
        if self._cutter is not None:
            self._cutter.shutdown(wait=True, cancel_futures=True)
            self._cutter = None
        if self.truth is not None:
            self.truth.write(self.truth_log_path, counters)
            self.truth = None

    # --- ground truth ---
    def keep_truth(self, seconds: float | None) -> TruthLog | None:
        """From the next period on, keep the last ``seconds`` of ground truth in a new ``TruthLog`` (None:
        keep none); returns it."""
        self.truth = TruthLog(seconds, self.period_s / self.machine.truth_substeps) if seconds else None
        return self.truth

    def _deliver(self, profile, time_s: float) -> None:
        if self.on_profile is not None:
            self.on_profile(profile, time_s)

    def _cut_done(self, future, time_s: float) -> None:
        if future.cancelled():
            return
        if future.exception() is not None:
            if self.on_cut_failed is not None:
                self.on_cut_failed(f"surface cut failed: {future.exception()}")
            return
        self._deliver(future.result(), time_s)
