"""The driver contract, implemented once: the loop around a hardware interface (ROS-free).

After ros2_control's controller manager, which owns the read / update / write cycle, the clock and the
claims on command interfaces; here the "update" is the controller's answer arriving over any transport.
The core holds the clock (lock-step or real time), the command buffer (fresh command, horizon
prediction, held voltage, 0 V through the slew limit: ``command_buffer``), the one commander
(``commander``), the applied voltages with their source and command index, the counters, and the
disarmed path (inactive: 0 V whatever arrives).  ``emit(sample, late)`` hands each sample to the
transport (the driver node publishes it; an in-process run calls its controller).

Clocks
- lock-step (simulated interfaces only): period k closes when the command answering sample k arrives
  (``offer``), or after ``lockstep_timeout_s`` (``lockstep_tick``, a miss);
- real time: sample n is due at t0 + n T (absolute deadlines, not a chain of sleeps); ``realtime_tick``
  closes every overdue period, each with its own voltages, publishes late ones (counted) and, beyond
  ``MAX_BEHIND_PERIODS``, skips publishing them (counted).

Bounds: every written voltage is finite and within +-``voltage_limit_v`` of the interface (clamped and
counted here whatever the commander sent, before the interface sees it).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .command_buffer import (FRESH, MAX_HORIZON_PERIODS, MAX_SPEED_DEVIATION_PCT, PROBE_LIMIT_UM, SOURCES,
                             CommandBuffer)
from .commander import CommanderLock
from .hardware_interface import DriverParameterError, HardwareInterface, SensorReading, check_interface

__all__ = ["DRIVER_PARAMETERS", "MODES", "DriverConfig", "DriverCore", "DriverParameterError", "DriverSample",
           "check_mode"]

MODES = ("lockstep", "realtime")
MAX_BEHIND_PERIODS = 1000  # real time: further behind than this, overdue samples are skipped, not published
LATENCY_BIN_US = 10.0      # histogram of sample -> fresh command latency (bounded memory for soaks)
LATENCY_BINS = 10_000      # up to 100 ms


# The driver node's own parameters, (default, description, declare limits); all read-only.  The hardware
# interface's come from its ``parameters``.
DRIVER_PARAMETERS = {
    "mode": ("lockstep", "'lockstep' (simulated time; simulated interfaces only) or 'realtime' (wall clock); "
             "controllers read it to know whether wall time between samples is a fault", {}),
    "control_rate_hz": (1000.0, "control rate [Hz], 1000..10000 (rig, family)", {}),
    "lockstep_timeout_s": (0.05, "lock-step: wait this long for a command [s]", {"float_range": (1e-4, 60.0)}),
    "lockstep_max_speed": (0.0, "lock-step: at most this many x real time (0 = as fast as the commands come; "
                           "slower consumers such as a camera in its own process need a limit)", {}),
    "slew_limit_v_per_s": (1.0e5, "driver slew limit for predicted, held and zero voltages [V/s] (the "
                           "controller's default)", {"float_range": (1e3, 1e7)}),
    "commander": ("", "obey only this node's commands (e.g. /top/lqg_controller; a relative name is in this "
                  "node's namespace); '' = lock onto the sender of the first valid command", {}),
    "command_timeout_periods": (5, "periods without a command before the actuators go to 0 V", {}),
    "max_horizon_periods": (MAX_HORIZON_PERIODS, "predicted periods per command at most: a longer horizon is cut "
                            "there (0 = predictions never applied)", {"int_range": (0, 1_000_000)}),
    "max_prediction_speed_deviation_pct": (MAX_SPEED_DEVIATION_PCT, "predictions end when the measured speed "
                                           "leaves the command's speed_rpm by more [%]",
                                           {"float_range": (0.01, 100.0)}),
    "probe_limit_um": (PROBE_LIMIT_UM, "predictions end when a probe reading's magnitude passes this [um]",
                       {"float_range": (0.1, 10_000.0)}),
    "max_samples": (0, "stop after this many samples (0 = run until shut down)", {}),
    "feed_every_samples": (10, "publish FeedSample every N samples", {}),
    "publish_clock": (True, "publish the plant time on /clock (for nodes with use_sim_time true); then this "
                      "node's use_sim_time must stay false", {}),
    "clock_every_samples": (1, "publish /clock before every N-th sample, >= 1", {"int_range": (1, 1_000_000)}),
}


@dataclass(frozen=True)
class DriverConfig:
    """The driver's own parameters (the interface has its own); checked at construction."""

    mode: str = "lockstep"
    period_s: float = 1e-3
    lockstep_timeout_s: float = 0.05
    lockstep_max_speed: float = 0.0
    max_samples: int = 0
    command_timeout_periods: int = 5
    slew_limit_v_per_s: float = 1.0e5
    max_horizon_periods: int = MAX_HORIZON_PERIODS
    max_prediction_speed_deviation_pct: float = MAX_SPEED_DEVIATION_PCT
    probe_limit_um: float = PROBE_LIMIT_UM
    commander: str = ""
    namespace: str = "/"

    def __post_init__(self):
        bad = DriverParameterError
        if self.mode not in MODES:
            raise bad(f"parameter mode = {self.mode!r}: expected one of {MODES}")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise bad(f"parameter control_rate_hz = {1.0 / self.period_s if self.period_s else math.inf}: "
                      "expected > 0 Hz")
        if not (math.isfinite(self.lockstep_max_speed) and self.lockstep_max_speed >= 0):
            raise bad(f"parameter lockstep_max_speed = {self.lockstep_max_speed}: expected >= 0 "
                      "(x real time, 0 = unlimited)")
        if not self.lockstep_timeout_s > 0:
            raise bad(f"parameter lockstep_timeout_s = {self.lockstep_timeout_s}: expected > 0")
        if self.command_timeout_periods < 1:
            raise bad(f"parameter command_timeout_periods = {self.command_timeout_periods}: expected >= 1")
        if self.max_samples < 0:
            raise bad(f"parameter max_samples = {self.max_samples}: expected >= 0")


def check_mode(mode: str, interface_class: type) -> None:
    """Lock-step needs a simulated interface (a rig cannot wait for its controller)."""
    if mode == "lockstep" and not interface_class.simulated:
        raise DriverParameterError(f"parameter mode = 'lockstep' with {interface_class.__name__}: a rig cannot "
                                   "wait for its controller; expected mode 'realtime' (lock-step needs a "
                                   "simulated interface)")


@dataclass(frozen=True, slots=True)
class DriverSample:
    """What the transport publishes for sample ``index``: the readings, what was applied over the period
    it closes (``applied_source`` one of SpindleSample.APPLIED_*, ``applied_command_index``) and the
    commander obeyed ('' before any)."""

    index: int
    reading: SensorReading
    applied_source: int
    applied_command_index: int
    commander: str


class DriverCore:
    """The driver loop around ``hardware`` (module docstring); ``emit(sample, late)`` publishes."""

    def __init__(self, hardware: HardwareInterface, config: DriverConfig,
                 emit: Callable[[DriverSample, bool], None]):
        check_mode(config.mode, type(hardware))
        check_interface(hardware, config.period_s)
        self.hw, self.config, self.emit = hardware, config, emit
        self.mode, self.period_s = config.mode, config.period_s
        self.buffer = CommandBuffer(hardware.voltage_limit_v, config.slew_limit_v_per_s * config.period_s,
                                    config.command_timeout_periods, config.max_horizon_periods,
                                    config.max_prediction_speed_deviation_pct, config.probe_limit_um)
        self.lock = CommanderLock(config.commander, namespace=config.namespace)   # the one sender obeyed
        self.armed = False              # active: commands are applied; otherwise 0 V whatever arrives
        self.armed_from = 0             # commands answering samples before the activation are stale
        self.ignored_commands = 0       # commands that arrived while not active
        self.clamped = 0                # written voltages the core clamped to the rated range
        self.finished = False
        self.reading = hardware.read()  # sample 0
        self.sample_index = 0           # the last sample published (control periods)
        self.answered = True            # the last published sample has its command
        self.samples_published = 0
        self.missed = 0                 # periods closed without their fresh command (lock-step timeouts, deadlines)
        self.stale_commands = 0         # duplicates, out of order, or answering a sample not published yet
        self.late_commands = 0          # answering an earlier sample: too late to apply, their horizon is used
        self.late_samples = 0           # real time: published more than one period after they were due
        self.skipped_samples = 0        # real time: never published, the core was too far behind
        self.applied_source, self.applied_index = FRESH, -1
        self._t0 = None                 # real time: wall time at which sample 0 was due
        self._pace_start = None         # lock-step: (wall, plant) time when pacing began
        self._publish_wall = np.zeros(1024)
        self._sample_rpm = np.zeros(1024)   # the speed each recent sample reported (a command's fallback speed)
        self._latency_hist = np.zeros(LATENCY_BINS + 1, dtype=np.int64)
        self.last_publish_wall = 0.0
        self._watchdog_wall = math.inf  # lock-step: wall time of the latest timeout check
        self._deferred = -1             # lock-step: the sample whose timeout a stall deferred

    # --- arming ---
    def arm(self) -> None:
        """Activate: no command or horizon from before applies."""
        self.buffer.forget()
        self.armed_from = self.sample_index
        self.hw.activate()
        self.armed = True

    def disarm(self) -> None:
        """0 V through the slew limit from now on, whatever arrives."""
        if self.armed:
            self.hw.deactivate()
        self.armed = False

    # --- one period ---
    def publish_sample(self, late: bool = False) -> None:
        """Hand the current sample to the transport (unless ``max_samples`` were published)."""
        if self.config.max_samples and self.samples_published >= self.config.max_samples:
            self.finished = True
            return
        n, r = self.sample_index, self.reading
        self.emit(DriverSample(n, r, self.applied_source, self.applied_index, self.lock.locked), late)
        self._sample_rpm[n % self._sample_rpm.size] = r.spindle_speed_rpm
        self.samples_published += 1
        self.late_samples += late
        self.answered = False
        self.last_publish_wall = self._publish_wall[n % self._publish_wall.size] = time.monotonic()

    def close_period(self) -> None:
        """Period n -> n+1: the voltages the command buffer picks (0 V when disarmed), bounded, written;
        sample n+1 read."""
        n, r0 = self.sample_index, self.reading
        if self.armed:
            probe = max(abs(r0.eddy_a_um), abs(r0.eddy_b_um))
            peak = r0.probe_peak_um
            if peak is None and len(r0.eddy_a_sub_um):
                peak = max(float(np.abs(r0.eddy_a_sub_um).max()), float(np.abs(r0.eddy_b_sub_um).max()))
            if peak is not None:
                probe = max(probe, peak)
            vb, vd, src, m = self.buffer.voltages_for(n, r0.spindle_speed_rpm, probe)
            if src != FRESH and self.samples_published:
                self.missed += 1
        else:
            vb, vd, src, m = self.buffer.zero_for(n)    # disarmed: 0 V through the slew limit
        self.hw.write(self._bounded(vb), self._bounded(vd))
        self.reading = r = self.hw.read()
        self.buffer.record_applied(r.applied_voltage_b_v, r.applied_voltage_d_v)
        self.applied_source, self.applied_index = src, m
        self.sample_index = n + 1

    def _bounded(self, v: float) -> float:
        limit = self.hw.voltage_limit_v
        if -limit <= v <= limit:
            return v
        self.clamped += 1
        return 0.0 if v != v else math.copysign(limit, v)

    # --- commands ---
    def offer(self, k: int, voltage_b_v: float, voltage_d_v: float, horizon_b_v=(), horizon_d_v=(),
              speed_rpm: float = 0.0) -> str:
        """The obeyed commander's answer to sample ``k``.  Returns what became of it: 'stale', 'ignored'
        (inactive), 'refused' (its voltages or horizon, by the buffer's envelope: ``buffer.last_refusal``),
        'late' (its period closed; its horizon still covers the next ones) or 'answered'.  In lock-step an
        answer to the current sample closes the period and publishes the next sample."""
        if k > self.sample_index or k <= self.buffer.index or k < self.armed_from:
            self.stale_commands += 1   # duplicated, out of order, or for a sample not published: never applied
            return "stale"
        if not self.armed:
            self.ignored_commands += 1     # inactive: 0 V; an answer still closes its period in lock-step
            if k == self.sample_index and not self.answered:
                self._answer()
            return "ignored"
        env = self.buffer.envelope
        refused = env["horizons_refused"] + env["commands_refused"]
        self.buffer.offer(k, voltage_b_v, voltage_d_v, horizon_b_v, horizon_d_v, speed_rpm,
                          self._sample_rpm[k % self._sample_rpm.size])
        verdict = "refused" if env["horizons_refused"] + env["commands_refused"] != refused else "answered"
        if k < self.sample_index:
            self.late_commands += 1
            return "late" if verdict == "answered" else verdict
        lat_us = 1e6 * (time.monotonic() - self._publish_wall[k % self._publish_wall.size])
        self._latency_hist[min(int(lat_us / LATENCY_BIN_US), LATENCY_BINS)] += 1
        self._answer()
        return verdict

    def _answer(self) -> None:
        self.answered = True
        if self.mode == "lockstep":
            self.close_period()
            self.pace()
            self.publish_sample()

    # --- clocks ---
    def pace(self) -> None:
        """Lock-step no faster than ``lockstep_max_speed`` x real time (sleeps at most 50 ms at a time)."""
        if not self.config.lockstep_max_speed:
            return
        now, sim = time.monotonic(), self.reading.time_s
        if self._pace_start is None:
            self._pace_start = (now, sim)
        ahead = (sim - self._pace_start[1]) / self.config.lockstep_max_speed - (now - self._pace_start[0])
        if ahead > 0.002:
            time.sleep(min(ahead, 0.05))

    def lockstep_tick(self, listeners_ready: Callable[[], bool], take_waiting: Callable[[], None]) -> None:
        """The lock-step watchdog: start once a controller listens; close a period whose command did not
        come within ``lockstep_timeout_s`` (``take_waiting`` first hands over commands already delivered)."""
        if self.finished:
            return
        if self.samples_published == 0:
            if listeners_ready():
                self.publish_sample()
            return
        now = time.monotonic()
        timeout_s = self.config.lockstep_timeout_s
        stalled = now - self._watchdog_wall > max(timeout_s, 0.02)
        self._watchdog_wall = now
        if self.answered or now - self.last_publish_wall <= timeout_s:
            return
        n = self.sample_index
        take_waiting()                  # arrived, but this timer was dispatched first
        if self.sample_index != n or self.answered:
            return                      # answered (lock-step advanced and published the next)
        # Only wall time this process could watch counts: after a stall of the whole process (callbacks
        # blocked, descheduled) the command gets one more watchdog period to be delivered, once per sample.
        if stalled and self._deferred != self.sample_index:
            self._deferred = self.sample_index
            return
        self.answered = True
        self.close_period()             # the command buffer: prediction, held voltage or 0 V
        self.publish_sample()

    def realtime_tick(self) -> int:
        """Deadline pacing (module docstring); returns how many periods behind the clock it found itself."""
        if self.config.max_samples and self.samples_published >= self.config.max_samples:
            self.finished = True
        if self.finished:
            return 0
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
            self.publish_sample()
            return 0
        due = int((now - self._t0) / self.period_s + 0.5)   # nearest: timer jitter of +-T/2 is not lateness
        behind = due - self.sample_index
        while self.sample_index < due:
            if self.config.max_samples and self.samples_published >= self.config.max_samples:
                self.finished = True          # a catch-up never closes a period past the last sample
                break
            self.close_period()
            n = self.sample_index
            if due - n >= MAX_BEHIND_PERIODS:
                self.skipped_samples += 1
                continue
            self.publish_sample(late=now - (self._t0 + n * self.period_s) > self.period_s)
            if self.finished:
                break
        return behind

    @property
    def started(self) -> bool:
        """Real time: whether the loop's clock has started (sample 0 published)."""
        return self._t0 is not None

    # --- counters ---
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
        """Every counter the driver reports on /diagnostics."""
        r = self.reading
        c = self.deadline_counters()
        return {"samples_published": self.samples_published, "missed": self.missed,
                "stale_commands": self.stale_commands, "clamped_commands": r.clamped_count + self.clamped,
                "nonfinite_commands": r.nonfinite_count + self.buffer.envelope["commands_refused"],
                "safe_stops": self.buffer.watchdog_trips, "commander": self.lock.locked or "none",
                "refused_commands": self.lock.refused_total, "commander_handovers": self.lock.handovers,
                **{k: c[k] for k in (*SOURCES, "driver_watchdog_trips", "late", "skipped", "late_commands",
                                     "latency_p50_us", "latency_p99_us")}, **self.buffer.envelope_counters()}
