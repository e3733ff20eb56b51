"""spindle_plant: the simulated machine behind the same topics a hardware driver publishes.

Publishes SpindleSample every control period and applies the ActuatorCommand that answers it;
also publishes the feed table (FeedSample) and the ground-truth cut surface (SurfaceProfile,
source GROUND_TRUTH, on its own topic, never mixed with the camera's measurement) with its exact
cuttermarks (SurfaceQuality, knife and turn of each mark, eq. 8.2, on GROUND_TRUTH_QUALITY).

Feed table and workpiece live in this node, not another: on the rig (and in any driver) both
encoders are latched by the same acquisition card at the same instant, and cutting the
workpiece needs the cutterhead trajectory and the table position on one time base.  Splitting
them would mean synchronising two clocks over DDS for no gain.

Modes
- lockstep (simulated time): sample k+1 is published only when the command answering sample k
  arrives, or after ``lockstep_timeout_s`` (a miss).
- realtime: samples are due at absolute times t0 + k T (deadline pacing, not a chain of sleeps);
  a command that has not arrived when its period closes is a missed deadline.  When the node
  falls behind the clock it steps every overdue period (each with its own voltages) and publishes
  the samples late, counted; beyond ``MAX_BEHIND_PERIODS`` it skips publishing them, counted.
What a period gets when its command is missing (the command horizon's prediction, the held
voltage, or 0 V through the slew limit): ``command_buffer.CommandBuffer``; each sample says what
was applied over the period it closes and where it came from, and /diagnostics counts each kind.

Lifecycle (a managed node, rclpy.lifecycle; a driver as ros2_control's hardware interface): unconfigured
(no machine, no samples) -> configure (parameters read, machine, command buffer, recorder, the loop) ->
inactive -> activate -> active (commands applied) -> deactivate -> inactive -> cleanup -> unconfigured.
Inactive, the loop runs as when active in both modes (samples, feed and ground truth flow: state is read
while inactive), but the actuators get 0 V whatever the commands, reached through the command buffer's slew
limit from the voltage last applied; such commands are counted (``ignored_commands``) and, in lock-step,
an answer still closes its period, so nothing waits for a timeout.  Activate arms the driver from a clean
buffer (no command or horizon from before applies) and clears the refused-sender ERROR: deactivate +
activate clears a fault.  ``autostart`` (read-only, default true) configures and activates in the
constructor, where a bad parameter is still a ValueError (one line, exit 2).

Diagnostics: "spindle_plant: driver" on /diagnostics at 1 Hz (and at once on a refused command): the
counters, the lifecycle state and the samples per second over the report window against control_rate_hz
(WARN beyond ``diagnostics.RATE_TOLERANCE`` in real time only; lock-step runs at the controller's pace).
Inactive or unconfigured is OK, saying so.

``truth_log_path``: keep the last ``truth_log_s`` of ground truth (cutterhead position, true
angle, applied voltage) and write it as .npz at cleanup or shutdown, with the driver's deadline counters.
The rows are the machine's integration sub-steps (0.1 ms, rig and family), the same trajectory the
in-process scenarios record at 10 kHz.

Time: with ``publish_clock`` (read-only, default true) the plant publishes its plant time (the samples'
stamps, from 0 at configure, in both modes) on /clock (rosgraph_msgs/Clock) just before every
``clock_every_samples``-th sample (default 1: a publish costs ~20 us, 2 % of a 1 kHz period, and subscribers
keep only the newest), so that nodes run with ``use_sim_time`` true follow it; its own /diagnostics are then
stamped with the last /clock value.  The plant cannot follow the clock it publishes (its loop and watchdog
timers would wait for themselves): ``use_sim_time`` true with ``publish_clock`` is refused.

``probe_oversampling`` N > 1: every sample also carries the probe readings at the end of each N-th
part of the period it closes (``eddy_a_sub_um``/``eddy_b_sub_um``, oldest first, the last equal to
``eddy_a_um``/``eddy_b_um``), picked from the machine's integration sub-steps; sample 0 closes no
period, so its arrays are empty, as they are always with N = 1.
"""
from __future__ import annotations

import array
import json
import math
import os
import sys
import tempfile
import time
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

from builtin_interfaces.msg import Time
from rclpy.lifecycle import LifecycleNode
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

import numpy as np

from planer_msgs.msg import (ActuatorCommand, FeedSample, MachiningParameters, SpindleSample, SurfaceProfile,
                             SurfaceQuality)
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import PERIOD_S as DIAGNOSTICS_PERIOD_S, DiagnosticReporter
from planer_tools.surface_stats import has_own_trough, rmax, width_sd_mm
from planer_tools.graph import publishers_on
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare, knife_positions_problem

from .command_buffer import (FRESH, MAX_HORIZON_PERIODS, MAX_SPEED_DEVIATION_PCT, PROBE_LIMIT_UM,
                             SOURCES, CommandBuffer)
from .commander import CommanderLock
from .feed_table import FeedTableConfig
from .imbalance import ImbalanceMass
from .machine import SimulatedSpindle, SpindleConfig
from .spindle_dynamics import PlantConfigError
from .surface_recorder import SurfaceRecorder

MODES = ("lockstep", "realtime")
GRAPH_POLL_S = 0.1        # how often the command topic's publishers are looked up [s]
TWO_PI = 2.0 * math.pi
INTRUSION_HOLD_S = 2.0    # /diagnostics stays at ERROR this long after a refused command [s]
MAX_BEHIND_PERIODS = 1000  # real time: further behind than this, overdue samples are skipped, not published
LATENCY_BIN_US = 10.0     # histogram of sample -> fresh command latency (bounded memory for soaks)
LATENCY_BINS = 10_000     # up to 100 ms
DIAGNOSTIC_TASK = "driver"  # status name "spindle_plant: driver"


class _TruthLog:
    """Ring buffer of the last ``seconds`` of ground truth at the machine's step."""

    FIELDS = ("sample_index", "time_s", "true_angle_rad", "revolution", "cutterhead_um", "voltage_v")

    def __init__(self, seconds: float, step_s: float):
        n = max(1, int(round(seconds / step_s)))
        self.arrays = {f: np.zeros(n, dtype=np.int64 if f in ("sample_index", "revolution") else np.float64)
                       for f in self.FIELDS}
        self._cols = [self.arrays[f] for f in self.FIELDS]
        self.size, self.i, self.full = n, 0, False

    def add(self, sample_index: int, t0_s: float, step_s: float, revolution: int, truth: np.ndarray,
            voltage_v: float) -> None:
        """One period's rows: ``truth`` (n, 2) = (angle from the period's start revolution, cutterhead um)."""
        n = truth.shape[0]
        i = self.i
        if i + n > self.size:                 # wrap: write row by row (rare)
            for j in range(n):
                self.add(sample_index, t0_s + j * step_s, step_s, revolution, truth[j:j + 1], voltage_v)
            return
        si, t, ang, rev, y, v = self._cols
        wraps = truth[:, 0] >= TWO_PI
        si[i:i + n] = sample_index
        t[i:i + n] = t0_s + step_s * np.arange(1, n + 1)
        ang[i:i + n] = truth[:, 0] - TWO_PI * wraps
        rev[i:i + n] = revolution + wraps
        y[i:i + n] = truth[:, 1]
        v[i:i + n] = voltage_v
        self.i = i + n
        if self.i == self.size:
            self.i, self.full = 0, True

    def write(self, path: str, deadline: dict) -> None:
        order = np.r_[self.i:self.size, 0:self.i] if self.full else np.arange(self.i)
        out = {f: a[order] for f, a in self.arrays.items()}
        out["deadline_json"] = np.array(json.dumps(deadline))
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=folder)
        os.close(fd)
        np.savez(tmp, **out)
        os.replace(tmp, path)


class PlantParameterError(ValueError):
    """A node parameter that cannot configure the plant; the message says which and why."""


def _stamp(time_s: float) -> Time:
    sec = int(math.floor(time_s))
    return Time(sec=sec, nanosec=int(round((time_s - sec) * 1e9)) % 1_000_000_000)


def _cut_block(block):
    """Worker-process entry: cut one recorded block (module-level so it pickles)."""
    return block.cut()


class SpindlePlantNode(ManagedCallbacks, LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("spindle_plant", **kwargs)
        self.autostart = declare(self, "autostart", True, "configure and activate at start (false: start "
                                 "unconfigured: no machine, no samples, until configured and activated)",
                                 read_only=True)
        self._declare_parameters()
        self.machine = None              # built by configure, dropped by cleanup
        self.lock = None                 # the commander lock, built by configure
        self._armed = False              # active: commands are applied; otherwise 0 V whatever arrives
        self._armed_from = 0             # commands answering samples before the activation are stale
        self._loop_timers = []
        self._cutter = None
        self.truth = self._truth_rows = None
        self.ignored_commands = 0        # commands that arrived while not active (node lifetime)
        self.finished = False
        self._reset_counters()
        self._command_publishers = set()  # fully qualified names publishing on the command topic (graph)
        self._undiscovered = 0            # publishers there whose node the graph does not know yet
        self._graph_checked_s = -1.0

        self.sample_pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.feed_pub = self.create_publisher(FeedSample, contract.FEED_SAMPLE, contract.CONTROL_STREAM)
        self.surface_pub = self.create_publisher(SurfaceProfile, contract.GROUND_TRUTH_PROFILE,
                                                 contract.GROUND_TRUTH_STREAM)
        self.quality_pub = self.create_publisher(SurfaceQuality, contract.GROUND_TRUTH_QUALITY, contract.RESULTS)
        self.publish_clock = self.get_parameter("publish_clock").value
        self.clock_pub = self.create_publisher(Clock, contract.CLOCK, contract.CLOCK_STREAM) \
            if self.publish_clock else None
        self._diag_base = (time.monotonic(), 0)   # report window start: time, samples published
        self._command_sub = self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND,
                                                     self._on_command, contract.CONTROL_STREAM)
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, diag.SPINDLE_HARDWARE_ID, self._judge,
                                              stamp=self._report_stamp)
        self.create_timer(GRAPH_POLL_S, self._poll_commanders)
        self._autostart(PlantParameterError)

    def _reset_counters(self):
        self.sample_index = 0           # the last sample published (control periods)
        self.answered = True            # the last published sample has its command
        self.samples_published = 0
        self.missed = 0                 # periods closed without their fresh command (lock-step timeouts, deadlines)
        self.stale_commands = 0         # duplicates, out of order, or answering a sample not published yet
        self.late_commands = 0          # answering an earlier sample: too late to apply, their horizon is used
        self.late_samples = 0           # real time: published more than one period after they were due
        self.skipped_samples = 0        # real time: never published, the node was too far behind
        self.profiles_published = 0
        self._clock_stamp = Time()      # the last plant time published on /clock (0 before any)
        self._applied_source, self._applied_index = FRESH, -1
        self._t0 = None                 # real time: wall time at which sample 0 was due
        self._pace_start = None         # (wall, simulated) time when pacing began
        self._publish_wall = np.zeros(1024)
        self._sample_rpm = np.zeros(1024)   # the speed each recent sample reported (a command's fallback speed)
        self._latency_hist = np.zeros(LATENCY_BINS + 1, dtype=np.int64)
        self._intrusion_s = -math.inf     # wall time of the latest refused command
        self._refusal_s = self._refusal_reported_s = -math.inf   # latest non-finite command / horizon refused
        self._refusals_logged = 0
        self._intruders_reported = set()
        self._last_publish_wall = 0.0
        self._watchdog_wall = math.inf      # lock-step: wall time of the latest timeout check
        self._deferred = -1                 # lock-step: the sample whose timeout a stall deferred

    # --- lifecycle ---
    def _configure(self):
        """Parameters, machine, command buffer, recorder, truth log and the loop's timers; raises
        PlantParameterError (a ValueError) on a bad value."""
        p = self._read_parameters()
        self.mode = p["mode"]
        self.max_samples = p["max_samples"]
        self.lockstep_timeout_s = p["lockstep_timeout_s"]
        self.max_speed = p["lockstep_max_speed"]
        self.feed_every = p["feed_every_samples"]
        self.clock_every = p["clock_every_samples"]
        self.command_timeout_periods = p["command_timeout_periods"]
        self.period_s = 1.0 / p["control_rate_hz"]
        self.truth_log_path = p["truth_log_path"]
        machine = SimulatedSpindle(self._config(p), seed=p["seed"])
        self.probe_oversampling = self._check_probe_oversampling(machine, p["probe_oversampling"], p["preset"])
        self._probe_rows = None          # the machine's probe readings at every sub-step of the last period
        self._sub_a = self._sub_b = array.array("d")     # what the next sample publishes
        if self.probe_oversampling > 1:
            rows = machine.truth_substeps
            self._probe_rows = np.zeros((rows, 2))
            every = rows // self.probe_oversampling
            self._probe_pick = slice(every - 1, None, every)   # ..., the period end last
        self.truth = self._truth_rows = None
        if self.truth_log_path:          # rows at the integration sub-steps (rig: 0.1 ms) between the samples
            rows = machine.truth_substeps
            self.truth = _TruthLog(p["truth_log_s"], self.period_s / rows)
            self._truth_rows = np.zeros((rows, 2))
        machine.set_feed_speed(p["feed_speed_mm_s"])
        self.recorder = None
        if p["surface_revs"] > 0:
            self.recorder = SurfaceRecorder(p["knife_radii_mm"], p["knife_positions_counts"], p["rpm"],
                                            p["feed_speed_mm_s"], revs_per_profile=p["surface_revs"],
                                            spacing_mm=p["surface_spacing_mm"])
        self.machining = MachiningParameters(knife_count=len(p["knife_radii_mm"]),
                                             knife_radii_mm=list(p["knife_radii_mm"]),
                                             spindle_speed_rpm=p["rpm"], feed_speed_mm_s=p["feed_speed_mm_s"])
        self.buffer = CommandBuffer(150.0, p["slew_limit_v_per_s"] * self.period_s, p["command_timeout_periods"],
                                    p["max_horizon_periods"], p["max_prediction_speed_deviation_pct"],
                                    p["probe_limit_um"])
        self.lock = CommanderLock(p["commander"], namespace=self.get_namespace())   # the one sender obeyed
        self._reset_counters()
        self.finished = False
        self.machine = machine
        self._diag_base = (time.monotonic(), 0)
        period = machine.config.control_period_s
        # Real time: a cut takes ~6 ms of numpy/Python, which in a thread starves the loop of the GIL
        # (measured: ~1000 missed deadlines/min, 27 ms gaps). It runs in its own process instead.
        self._cutter = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) \
            if self.mode == "realtime" and self.recorder is not None else None
        if self.mode == "realtime":
            # A worker holding the GIL would delay the loop by up to the 5 ms default switch interval.
            sys.setswitchinterval(min(sys.getswitchinterval(), period / 5))
            self._loop_timers = [self.create_timer(period, self._on_realtime_tick)]
        else:
            # Starts the loop once a controller listens; afterwards only catches missed answers.
            self._loop_timers = [self.create_timer(min(self.lockstep_timeout_s / 2, 0.05), self._on_lockstep_watchdog)]

    def _release_configuration(self):
        """Back to unconfigured: no loop, no machine; the truth log written, the cut worker stopped."""
        for timer in self._loop_timers:
            self.destroy_timer(timer)
        self._loop_timers = []
        if self._cutter is not None:
            self._cutter.shutdown(wait=True, cancel_futures=True)
            self._cutter = None
        if self.truth is not None and self.machine is not None:
            try:
                self.truth.write(self.truth_log_path, self.deadline_counters())
            except OSError as exc:
                self.get_logger().error(f"truth log {self.truth_log_path} not written: {exc}")
        self.truth = self._truth_rows = None
        self.machine = None

    def _arm(self):
        """Activate: no command or horizon from before applies; the refused-sender state is cleared."""
        self.buffer.forget()
        self._armed_from = self.sample_index
        self._intrusion_s, self._intruders_reported = -math.inf, set()

    def _state_label(self) -> str:
        if self._armed:
            return "active"
        return "inactive" if self.machine is not None else "unconfigured"

    # --- parameters ---
    def _declare_parameters(self) -> None:
        # Every parameter is read at configure (the machine, its buffers and timers are built from them):
        # read-only, so that a set at run time is refused ("read-only") rather than accepted and ignored.
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        p = {
            "preset": d("preset", "rig", "plant model: 'rig' (physical, 10 kHz), 'appendix-b' (identified, 1 kHz) or "
                        "'family' (a rig-like machine drawn from plant_seed, 10 kHz)"),
            "plant_seed": d("plant_seed", 0, "draws the family plant (used with preset 'family'): same plant_seed => "
                            "same machine, whatever the noise seed"),
            "probe_oversampling": d("probe_oversampling", 0, "probe readings per period published in "
                                    "eddy_a_sub_um/eddy_b_sub_um; 0 = one per integration sub-step (10 for rig "
                                    "and family at 1 kHz, none at 10 kHz and for appendix-b); 1 = none (empty "
                                    "arrays)"),
            "hold": d("hold", "zoh", "the driver's set-point hold over the period: 'zoh' (held) or 'linear' "
                      "(ramped from the previous set-point to the new one at the integration step, reached "
                      "at the period's end; rig and family); the controller learns it from its sweep"),
            "mode": d("mode", "lockstep", "'lockstep' (simulated time) or 'realtime' (wall clock); read-only, "
                      "controllers read it to know whether wall time between samples is a fault"),
            "control_rate_hz": d("control_rate_hz", 1000.0, "control rate [Hz], 1000..10000 (rig, family)"),
            "rpm": d("rpm", 3000.0, "spindle speed [rpm], 600..6000"),
            "knife_radii_mm": d("knife_radii_mm", [60.0, 59.988, 59.998, 60.001], "cutting radius per knife [mm]"),
            "knife_positions_counts": d("knife_positions_counts", [60, 560, 1060, 1560],
                                        "encoder count at which each knife is lowest (0..1999)"),
            "imbalance_mass_g": d("imbalance_mass_g", 0.0, "added imbalance mass [g] (0 = none), at most 500",
                                  float_range=(0.0, 500.0)),
            "imbalance_radius_mm": d("imbalance_radius_mm", 35.0, "radius of the added mass [mm], > 0"),
            "imbalance_angle_rad": d("imbalance_angle_rad", 0.0, "spindle angle of the added mass [rad]"),
            "residual_imbalance": d("residual_imbalance", True, "include the rig's residual imbalance (Table 6.2)"),
            "cutting_forces": d("cutting_forces", False, "impulsive cutting force per knife engagement"),
            "feed_speed_mm_s": d("feed_speed_mm_s", 200.0, "feed speed [mm/s]", float_range=(0.0, 1670.0)),
            "feed_max_mm_s": d("feed_max_mm_s", 500.0, "feed table speed limit [mm/s] (rig 500, up to 1670)"),
            "seed": d("seed", 0, "noise seed; same seed => bit-identical lock-step runs"),
            "lockstep_timeout_s": d("lockstep_timeout_s", 0.05, "lock-step: wait this long for a command [s]",
                                    float_range=(1e-4, 60.0)),
            "lockstep_max_speed": d("lockstep_max_speed", 0.0,
                                    "lock-step: at most this many x real time (0 = as fast as the commands "
                                    "come; slower consumers such as a camera in its own process need a limit)"),
            "slew_limit_v_per_s": d("slew_limit_v_per_s", 1.0e5, "driver slew limit for predicted, held and "
                                    "zero voltages [V/s] (the controller's default)", float_range=(1e3, 1e7)),
            "truth_log_path": d("truth_log_path", "", "write the last truth_log_s of ground truth and the deadline "
                                "counters as .npz here at shutdown ('' = off)"),
            "truth_log_s": d("truth_log_s", 60.0, "seconds of ground truth the truth log keeps",
                             float_range=(0.01, 600.0)),
            "commander": d("commander", "", "obey only this node's commands (e.g. /top/lqg_controller; a relative "
                           "name is in this node's namespace); '' = lock onto the sender of the first valid command"),
            "command_timeout_periods": d("command_timeout_periods", 5,
                                         "periods without a command before the actuators go to 0 V"),
            "max_horizon_periods": d("max_horizon_periods", MAX_HORIZON_PERIODS,
                                     "predicted periods per command at most: a longer horizon is cut there "
                                     "(0 = predictions never applied)", int_range=(0, 1_000_000)),
            "max_prediction_speed_deviation_pct": d(
                "max_prediction_speed_deviation_pct", MAX_SPEED_DEVIATION_PCT,
                "predictions end when the measured speed leaves the command's speed_rpm by more [%]",
                float_range=(0.01, 100.0)),
            "probe_limit_um": d("probe_limit_um", PROBE_LIMIT_UM, "predictions end when a probe reading's "
                                "magnitude passes this [um]", float_range=(0.1, 10_000.0)),
            "max_samples": d("max_samples", 0, "stop after this many samples (0 = run until shut down)"),
            "feed_every_samples": d("feed_every_samples", 10, "publish FeedSample every N samples"),
            "publish_clock": d("publish_clock", True, "publish the plant time on /clock (for nodes with "
                               "use_sim_time true); then this node's use_sim_time must stay false"),
            "clock_every_samples": d("clock_every_samples", 1, "publish /clock before every N-th sample, >= 1",
                                     int_range=(1, 1_000_000)),
            "surface_revs": d("surface_revs", 3, "revolutions per ground-truth profile (0 = off)"),
            "surface_spacing_mm": d("surface_spacing_mm", 0.01, "ground-truth profile spacing [mm], 0.001..0.1",
                                    float_range=(0.001, 0.1)),
        }
        self._parameter_names = tuple(p)

    def _read_parameters(self) -> dict:
        """The parameters' values, checked; raises PlantParameterError on a bad one."""
        p = {name: self.get_parameter(name).value for name in self._parameter_names}
        if p["mode"] not in MODES:
            raise PlantParameterError(f"parameter mode = {p['mode']!r}: expected one of {MODES}")
        if p["publish_clock"] and self.get_parameter("use_sim_time").value:
            raise PlantParameterError("parameter use_sim_time = true with publish_clock = true: the plant publishes "
                                      "/clock and cannot follow it; expected use_sim_time false (or publish_clock "
                                      "false to follow another clock)")
        rate = p["control_rate_hz"]
        if not (math.isfinite(rate) and rate > 0):
            raise PlantParameterError(f"parameter control_rate_hz = {rate}: expected > 0 Hz")
        bad_radii = [r for r in p["knife_radii_mm"] if not (math.isfinite(r) and 10.0 <= r <= 500.0)]
        if bad_radii:
            raise PlantParameterError(f"parameter knife_radii_mm has {bad_radii[0]!r}: expected radii of 10..500 mm")
        if problem := knife_positions_problem(p["knife_positions_counts"]):
            raise PlantParameterError(problem)
        if len(p["knife_positions_counts"]) != len(p["knife_radii_mm"]):
            raise PlantParameterError(
                f"parameter knife_positions_counts has {len(p['knife_positions_counts'])} entries: expected one "
                f"per knife ({len(p['knife_radii_mm'])} radii in knife_radii_mm)")
        if not (math.isfinite(p["lockstep_max_speed"]) and p["lockstep_max_speed"] >= 0):
            raise PlantParameterError(f"parameter lockstep_max_speed = {p['lockstep_max_speed']}: expected >= 0 "
                                      "(x real time, 0 = unlimited)")
        for name in ("lockstep_timeout_s", "surface_spacing_mm"):
            if not p[name] > 0:
                raise PlantParameterError(f"parameter {name} = {p[name]}: expected > 0")
        if p["command_timeout_periods"] < 1:
            raise PlantParameterError(f"parameter command_timeout_periods = {p['command_timeout_periods']}: "
                                      "expected >= 1")
        for name in ("max_samples", "surface_revs"):
            if p[name] < 0:
                raise PlantParameterError(f"parameter {name} = {p[name]}: expected >= 0")
        if p["feed_every_samples"] < 1:
            raise PlantParameterError(f"parameter feed_every_samples = {p['feed_every_samples']}: expected >= 1")
        return p

    @staticmethod
    def _check_probe_oversampling(machine, n: int, preset: str) -> int:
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
            raise PlantParameterError(f"parameter probe_oversampling = {n}: expected 0 (all sub-steps) or one of "
                                      f"{allowed} ({why})")
        return n

    @staticmethod
    def _config(p) -> SpindleConfig:
        try:
            added = ()
            if p["imbalance_mass_g"] != 0.0:
                added = (ImbalanceMass(p["imbalance_mass_g"], p["imbalance_radius_mm"], p["imbalance_angle_rad"]),)
            elif not p["imbalance_radius_mm"] > 0:
                raise PlantParameterError(
                    f"parameter imbalance_radius_mm = {p['imbalance_radius_mm']}: expected > 0 mm")
            kwargs = {} if p["residual_imbalance"] else {"residual": None}
            return SpindleConfig(
                preset=p["preset"], rpm=p["rpm"], control_period_s=1.0 / p["control_rate_hz"],
                knife_count=len(p["knife_radii_mm"]), knife_radii_mm=tuple(p["knife_radii_mm"]),
                knife_angles_counts=tuple(p["knife_positions_counts"]), added_imbalance=added,
                cutting_enabled=p["cutting_forces"], feed=FeedTableConfig(max_speed_mm_s=p["feed_max_mm_s"]),
                plant_seed=p["plant_seed"], hold=p["hold"], **kwargs)
        except PlantConfigError as exc:
            raise PlantParameterError(f"bad plant parameters: {exc}") from None

    # --- the loop ---
    def _publish_sample(self, late: bool = False):
        if self.max_samples and self.samples_published >= self.max_samples:
            self.finished = True
            return
        r = self.machine.last_reading
        n = self.sample_index
        stamp = _stamp(r.time_s)
        if self.clock_pub is not None and n % self.clock_every == 0:
            self._clock_stamp = stamp
            self.clock_pub.publish(Clock(clock=stamp))     # before the sample: its stamp is already "now"
        self.sample_pub.publish(SpindleSample(
            header=Header(stamp=stamp, frame_id=frames.SENSOR), sample_index=n, period_s=self.period_s,
            encoder_count=r.encoder_count, revolution=r.revolution, index_seen=r.index_seen,
            angle_rad=r.angle_rad, eddy_a_um=r.eddy_a_um, eddy_b_um=r.eddy_b_um, eddy_a_sub_um=self._sub_a,
            eddy_b_sub_um=self._sub_b, spindle_speed_rpm=r.rpm,
            applied_voltage_b_v=r.applied_voltage_b_v, applied_voltage_d_v=r.applied_voltage_d_v,
            applied_source=self._applied_source, applied_command_index=self._applied_index,
            commander=self.lock.locked))
        if n % self.feed_every == 0:
            self.feed_pub.publish(FeedSample(
                header=Header(stamp=stamp, frame_id=frames.WORKPIECE), sample_index=n,
                position_counts=r.feed_position_count,
                position_mm=r.feed_position_mm, speed_mm_s=r.feed_speed_mm_s,
                mm_per_count=self.machine.config.feed.mm_per_count))
        self._sample_rpm[n % self._sample_rpm.size] = r.rpm
        self.samples_published += 1
        self.late_samples += late
        self.answered = False
        self._last_publish_wall = self._publish_wall[n % self._publish_wall.size] = time.monotonic()

    def _advance(self):
        """Close period n -> n+1: the voltages the command buffer picks, held over the machine's
        steps; record the truth log and the cut surface."""
        n = self.sample_index
        if self._armed:
            r0 = self.machine.last_reading        # sample n: what the envelope checks predictions against
            probe = max(abs(r0.eddy_a_um), abs(r0.eddy_b_um))
            if self._probe_rows is not None:
                probe = max(probe, float(np.abs(self._probe_rows).max()))
            vb, vd, src, m = self.buffer.voltages_for(n, r0.rpm, probe)
            if src != FRESH and self.samples_published:
                self.missed += 1
        else:
            vb, vd, src, m = self.buffer.zero_for(n)    # disarmed: 0 V through the slew limit
        probes = self._probe_rows
        if self.truth is None:
            r = self.machine.step(vb, vd) if probes is None else self.machine.step(vb, vd, probes=probes)
        else:
            prev = self.machine.last_reading
            r = self.machine.step(vb, vd, self._truth_rows, probes)
            rows = self._truth_rows.shape[0]
            self.truth.add(n, prev.time_s, self.period_s / rows, prev.revolution, self._truth_rows,
                           0.5 * (r.applied_voltage_d_v - r.applied_voltage_b_v))
        if probes is not None:
            pick = probes[self._probe_pick]
            self._sub_a = array.array("d", pick[:, 0].tobytes())
            self._sub_b = array.array("d", pick[:, 1].tobytes())
        self.buffer.record_applied(r.applied_voltage_b_v, r.applied_voltage_d_v)
        self._applied_source, self._applied_index = src, m
        self.sample_index = n + 1
        if self.recorder is not None:
            block = self.recorder.add_deferred(r.time_s, r.true_angle_rad, r.cutterhead_vertical_um,
                                               r.cutterhead_horizontal_um, r.feed_position_mm, r.feed_speed_mm_s)
            if block is not None:
                if self._cutter is None:        # lock-step: simulated time waits, cut here
                    self._publish_profile(block.cut(), r.time_s)
                else:                           # real time: a cut takes ms, keep it off the loop
                    future = self._cutter.submit(_cut_block, block)
                    future.add_done_callback(lambda f, t=r.time_s: self._publish_cut(f, t))

    # --- one commander ---
    def _poll_commanders(self):
        """Refresh who publishes commands; release the lock when the locked commander has gone."""
        self._command_publishers, self._undiscovered = publishers_on(self, contract.ACTUATOR_COMMAND)
        self._graph_checked_s = time.monotonic()
        if self.lock is not None and (gone := self.lock.release_if_gone(self._command_publishers, self._undiscovered)):
            self.get_logger().warning(f"commander {gone} left the graph: the next valid sender takes over")

    def _obeys(self, msg: ActuatorCommand) -> bool:
        expected = self.lock.configured or self.lock.locked
        could_lead = msg.commander and (not expected or msg.commander == expected)
        if could_lead and msg.commander not in self._command_publishers \
                and time.monotonic() - self._graph_checked_s > 0.02:
            self._poll_commanders()   # a commander just discovered: look again before refusing (at most 50 Hz)
        verdict = self.lock.check(msg.commander, self._command_publishers, self._undiscovered)
        if verdict.reason and verdict.apply:
            self.get_logger().info(f"commands: {verdict.reason}")
        if verdict.apply:
            return True
        self._intrusion_s = time.monotonic()
        name = msg.commander or "<unnamed>"
        if name not in self._intruders_reported:
            self._intruders_reported.add(name)
            self.get_logger().error(f"command from {name} refused: {verdict.reason}")
            self.diagnostics.publish(advance=False)   # at once, not at the next 1 Hz report
        return False

    def _on_command(self, msg: ActuatorCommand):
        if self.machine is None:
            self.ignored_commands += 1     # unconfigured: no machine
            return
        if not self._obeys(msg):
            return                     # never applied, counted per claimed sender
        k = msg.sample_index
        if k > self.sample_index or k <= self.buffer.index or k < self._armed_from:
            self.stale_commands += 1   # duplicated, out of order, or for a sample not published: never applied
            return
        if not self._armed:
            self.ignored_commands += 1     # inactive: 0 V; an answer still closes its period in lock-step
            if k == self.sample_index and not self.answered:
                self.answered = True
                if self.mode == "lockstep":
                    self._advance()
                    self._pace()
                    self._publish_sample()
            return
        # Non-finite voltages or horizons: refused by the buffer (the envelope); beyond +-150 V the plant core
        # clamps and counts them.
        refused = self.buffer.envelope["horizons_refused"] + self.buffer.envelope["commands_refused"]
        self.buffer.offer(k, msg.voltage_b_v, msg.voltage_d_v, msg.horizon_voltage_b_v, msg.horizon_voltage_d_v,
                          msg.speed_rpm, self._sample_rpm[k % self._sample_rpm.size])
        if self.buffer.envelope["horizons_refused"] + self.buffer.envelope["commands_refused"] != refused:
            self._refusal_s = time.monotonic()
            if self._refusals_logged < 10:
                self._refusals_logged += 1
                self.get_logger().warning(f"from {msg.commander}: {self.buffer.last_refusal}")
            if time.monotonic() - self._refusal_reported_s > DIAGNOSTICS_PERIOD_S:
                self._refusal_reported_s = time.monotonic()
                self.diagnostics.publish(advance=False)   # at once (at most once a report period)
        if k < self.sample_index:
            self.late_commands += 1    # its period has closed; its horizon still covers the next ones
            return
        self.answered = True
        lat_us = 1e6 * (time.monotonic() - self._publish_wall[k % self._publish_wall.size])
        self._latency_hist[min(int(lat_us / LATENCY_BIN_US), LATENCY_BINS)] += 1
        if self.mode == "lockstep":
            self._advance()
            self._pace()
            self._publish_sample()

    def _pace(self):
        """Lock-step no faster than ``lockstep_max_speed`` x real time (sleeps at most 50 ms at a time)."""
        if not self.max_speed:
            return
        now, sim = time.monotonic(), self.machine.last_reading.time_s
        if self._pace_start is None:
            self._pace_start = (now, sim)
        ahead = (sim - self._pace_start[1]) / self.max_speed - (now - self._pace_start[0])
        if ahead > 0.002:
            time.sleep(min(ahead, 0.05))

    def _on_lockstep_watchdog(self):
        if self.finished:
            return
        if self.samples_published == 0:
            if self.sample_pub.get_subscription_count() > 0 and self.count_publishers(contract.ACTUATOR_COMMAND) > 0:
                self._publish_sample()
            return
        now = time.monotonic()
        stalled = now - self._watchdog_wall > max(self.lockstep_timeout_s, 0.02)
        self._watchdog_wall = now
        if self.answered or now - self._last_publish_wall <= self.lockstep_timeout_s:
            return
        n = self.sample_index
        self._take_waiting_commands()       # arrived, but this timer was dispatched first
        if self.sample_index != n:
            return                          # answered (lock-step advanced and published the next)
        # Only wall time this node could watch counts: after a stall of the whole process (callbacks
        # blocked, descheduled) the command gets one more watchdog period to be delivered, once per sample.
        if stalled and self._deferred != self.sample_index:
            self._deferred = self.sample_index
            return
        self.answered = True
        self._advance()                # the command buffer: prediction, held voltage or 0 V
        self._publish_sample()

    def _take_waiting_commands(self):
        """Handle the commands already delivered to the subscription, oldest first, until one answers."""
        sub, n = self._command_sub, self.sample_index
        while self.sample_index == n and not self.answered:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            self._on_command(taken[0])

    def _on_realtime_tick(self):
        """Deadline pacing: sample n is due at t0 + n T; step every overdue period, publish late ones
        (counted), skip publishing beyond MAX_BEHIND_PERIODS (counted)."""
        if self.max_samples and self.samples_published >= self.max_samples:
            self.finished = True
        if self.finished:
            return
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
            self._diag_base = (now, self.samples_published)     # the rate window starts with the loop
            self._publish_sample()
            return
        due = int((now - self._t0) / self.period_s + 0.5)   # nearest: timer jitter of +-T/2 is not lateness
        behind = due - self.sample_index
        while self.sample_index < due:
            self._advance()
            n = self.sample_index
            if due - n >= MAX_BEHIND_PERIODS:
                self.skipped_samples += 1
                continue
            self._publish_sample(late=now - (self._t0 + n * self.period_s) > self.period_s)
            if self.finished:
                return
        if behind > 1:
            self.get_logger().debug(f"{behind} periods behind the clock at sample {self.sample_index}")

    def _publish_cut(self, future, time_s: float):
        if future.cancelled() or future.exception() is not None:
            self.get_logger().error(f"surface cut failed: {future.exception()}")
            return
        self._publish_profile(future.result(), time_s)

    def _publish_profile(self, profile, time_s: float):
        msg = SurfaceProfile(source=SurfaceProfile.SOURCE_GROUND_TRUTH, sample_spacing_mm=profile.spacing_mm,
                             start_position_mm=profile.start_position_mm,
                             heights=profile.heights_um.tolist(), normalised=False, params=self.machining)
        msg.header.stamp = _stamp(time_s)
        msg.header.frame_id = frames.WORKPIECE
        self.surface_pub.publish(msg)
        self.quality_pub.publish(self._ground_truth_quality(profile, msg.header))
        self.profiles_published += 1

    def _ground_truth_quality(self, profile, header) -> SurfaceQuality:
        """The profile's cuttermarks exactly as ECAT cut them (section 3.5), with the knife and turn of
        each, eq. 8.2 over the profile's revolutions (vanished marks count as width 0)."""
        t = profile.surface.marks
        offset = profile.start_position_mm - float(profile.surface.x_mm[0])   # ECAT x -> workpiece x
        own = has_own_trough(t.left_um, t.right_um, t.bottom_um)   # slivers' lowest points are cusps
        p = self.machining
        pitch = p.feed_speed_mm_s / (p.knife_count * p.spindle_speed_rpm / 60.0)   # eq. 3.1
        expected = p.knife_count * self.recorder.revs_per_profile
        return SurfaceQuality(
            header=header, source=SurfaceProfile.SOURCE_GROUND_TRUTH, mark_x_mm=(t.x_mm + offset).tolist(),
            mark_width_mm=t.width_mm.tolist(), mark_height_um=t.height_um.tolist(), heights_normalised=False,
            mark_knife=t.knife.tolist(), mark_revolution=(profile.first_revolution + t.revolution).tolist(),
            desired_pitch_mm=float(pitch), width_sd_mm=width_sd_mm(t.width_mm, pitch, expected),
            rmax_um=rmax(profile.heights_um), visible_knives=list(profile.surface.visible_knives),
            mark_left_mm=(t.left_mm + offset).tolist(), mark_right_mm=(t.right_mm + offset).tolist(),
            mark_bottom_um=np.where(own, t.bottom_um, np.nan).tolist())

    def destroy_node(self):
        self._armed = False
        self._release_configuration()
        return super().destroy_node()

    @property
    def safe_stops(self) -> int:
        """Times the actuators fell to 0 V for lack of a usable command (driver watchdog trips)."""
        return self.buffer.watchdog_trips

    def latency_percentile_us(self, q: float) -> float:
        """q-th percentile of sample publish -> fresh command arrival [us] (NaN before any)."""
        h = self._latency_hist
        total = int(h.sum())
        if total == 0:
            return math.nan
        i = int(np.searchsorted(np.cumsum(h), q / 100.0 * total))
        return (i + 0.5) * LATENCY_BIN_US

    def deadline_counters(self) -> dict:
        """What each period got and how the clock was kept (the ``deadline`` of the real-time scenarios)."""
        return {"mode": self.mode, "samples": self.samples_published, **self.buffer.counters(),
                **self.buffer.envelope_counters(),
                "late": self.late_samples, "skipped": self.skipped_samples, "stale_commands": self.stale_commands,
                "late_commands": self.late_commands, "missed": self.missed,
                "latency_p50_us": self.latency_percentile_us(50), "latency_p99_us": self.latency_percentile_us(99)}

    def counters(self) -> dict:
        r = self.machine.last_reading
        c = self.deadline_counters()
        return {"samples_published": self.samples_published, "missed": self.missed,
                "stale_commands": self.stale_commands, "clamped_commands": r.clamped_count,
                "nonfinite_commands": r.nonfinite_count + self.buffer.envelope["commands_refused"],
                "profiles_published": self.profiles_published,
                "safe_stops": self.buffer.watchdog_trips, "commander": self.lock.locked or "none",
                "refused_commands": self.lock.refused_total, "commander_handovers": self.lock.handovers,
                **{k: c[k] for k in (*SOURCES, "driver_watchdog_trips", "late", "skipped", "late_commands",
                                     "latency_p50_us", "latency_p99_us")}, **self.buffer.envelope_counters()}

    def _judge(self, advance: bool):
        """The driver's status on /diagnostics; ``advance``: the 1 Hz report, which starts a new rate window."""
        now = time.monotonic()
        t0, samples0 = self._diag_base
        if advance:
            self._diag_base = (now, self.samples_published)
        state = self._state_label()
        if self.machine is None:
            return diag.OK, "unconfigured (lifecycle): no machine, no samples", {
                "lifecycle_state": state, "ignored_commands": self.ignored_commands}
        c = self.counters()
        counted = [(k, str(v)) for k, v in c.items()]
        rate_hz = (self.samples_published - samples0) / max(now - t0, 1e-6)
        expected_hz = 1.0 / self.period_s
        judged = self._armed and self.mode == "realtime" and not self.finished   # lock-step: the controller's pace
        rate = {"lifecycle_state": state, "ignored_commands": self.ignored_commands, "sample_rate_hz": rate_hz,
                "expected_rate_hz": expected_hz, "rate_checked": judged}
        message = (f"{c['clamped_commands']} commands clamped to +-150 V, {c['nonfinite_commands']} non-finite, "
                   f"{c['missed']} missed ({self.mode}): periods {c['fresh']} fresh, {c['predicted']} predicted, "
                   f"{c['held']} held, {c['zero']} zero, {c['driver_watchdog_trips']} watchdog trips; "
                   f"samples {c['late']} late, {c['skipped']} skipped; {rate_hz:.0f} samples/s")
        if not self._armed:
            return diag.OK, (f"inactive (lifecycle): 0 V whatever the commands ({self.ignored_commands} "
                             f"ignored); " + message), diag.key_values(rate) + counted
        # a missed deadline the horizon covered costs nothing: only held/zero periods and skips warn
        unsafe = c["held"] + c["driver_watchdog_trips"] + c["skipped"]
        bad = c["clamped_commands"] + c["nonfinite_commands"] + c["horizons_refused"]
        level = diag.worst(diag.WARN if bad or unsafe else diag.OK,
                           diag.rate_level(rate_hz, expected_hz, judged))
        if now - self._refusal_s < INTRUSION_HOLD_S:
            message = (f"refused from {c['commander']}: {self.buffer.last_refusal} ({c['horizons_refused']} horizons, "
                       f"{c['commands_refused']} commands refused); " + message)
        if level == diag.WARN and (problem := judged and diag.rate_problem(rate_hz, expected_hz)):
            message = f"{problem}; " + message
        if now - self._intrusion_s < INTRUSION_HOLD_S:
            level = diag.ERROR
            others = ", ".join(f"{n} ({k})" for n, k in sorted(self.lock.refused.items()))
            message = f"commands from other senders refused: {others}; obeying {c['commander']}; " + message
        refused = [(f"refused_from {n}", str(k)) for n, k in sorted(self.lock.refused.items())]
        return level, message, counted + diag.key_values(rate) + refused

    def _report_stamp(self):
        """Reports in plant time while the plant publishes /clock (its last value), else the node's clock."""
        return self._clock_stamp if self.publish_clock else self.get_clock().now().to_msg()


def main(argv=None) -> int:
    return run_node(SpindlePlantNode, argv)


if __name__ == "__main__":
    sys.exit(main())
