"""spindle_plant: the driver node, hosting one hardware interface (the simulated machine by default) behind
the driver contract's topics; loop, clocks, command buffer, commander and counters are ``driver_core``.

``hardware_interface`` (read-only, ``package.module:Class``) names the interface; its parameters are declared
beside the driver's, all read-only (read at configure: a set at run time is refused, not ignored).  Readings
with a feed encoder also give FeedSample; an interface with ``on_profile`` (the simulator) gives the
ground-truth surface (SurfaceProfile, source GROUND_TRUTH) and its cuttermarks (SurfaceQuality, eq. 8.2) on
their own topics.  Writing a driver for a rig: ``docs/driver.md``.

Lifecycle as ros2_control's hardware interface: inactive, the loop runs but the actuators get 0 V through the
slew limit (``ignored_commands``); activate arms from a clean buffer and clears the refused-sender ERROR;
``autostart`` configures and activates in the constructor.  Diagnostics: ``driver_status``.  With
``publish_clock`` the plant time goes on /clock (``use_sim_time`` true with it is refused).
"""
from __future__ import annotations

import math
import sys
import time

from rclpy.lifecycle import LifecycleNode
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from planer_msgs.msg import ActuatorCommand, FeedSample, MachiningParameters, SpindleSample, SurfaceProfile, \
    SurfaceQuality
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import PERIOD_S as DIAGNOSTICS_PERIOD_S, DiagnosticReporter
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import SwitchInterval, run_node
from planer_tools.ros_params import declare

from .commander_gate import CommanderGate
from .driver_core import DRIVER_PARAMETERS, DriverConfig, DriverCore, DriverParameterError, check_mode
from .driver_status import judge_driver
from .ground_truth import profile_message, quality_message, stamp
from .hardware_interface import build_interface, load_interface

DIAGNOSTIC_TASK = "driver"  # status name "spindle_plant: driver"
DEFAULT_INTERFACE = "plant_sim.simulator_interface:SimulatorInterface"


class SpindlePlantNode(ManagedCallbacks, LifecycleNode):
    def __init__(self, node_name: str = "spindle_plant", **kwargs):
        super().__init__(node_name, **kwargs)
        self.core = self.hardware = None     # built by configure, dropped by cleanup
        self._holds_switch_interval = False
        self._loop_timers = []
        ro = lambda name, spec: declare(self, name, spec[0], spec[1], read_only=True, **(spec[2] if len(spec) > 2 else {}))  # noqa: E731,E501
        self.autostart = ro("autostart", (True, "configure and activate at start (false: start unconfigured: no "
                                          "interface, no samples, until configured and activated)"))
        entry = ro("hardware_interface", (DEFAULT_INTERFACE, "the hardware interface, 'package.module:Class' (a "
                                          "plant_sim.hardware_interface.HardwareInterface); read-only"))
        try:
            self.interface_class = load_interface(entry)
        except ValueError as exc:
            self.destroy_node()
            raise DriverParameterError(str(exc)) from None
        own = {**DRIVER_PARAMETERS, **self.interface_class.parameters}
        for name, spec in own.items():
            ro(name, spec)
        self._parameter_names, self._interface_names = tuple(own), tuple(self.interface_class.parameters)
        self._ignored = 0                    # commands that arrived while unconfigured or inactive (node lifetime)
        self.profiles_published = 0
        self._clock_stamp = stamp(0.0)       # the last plant time published on /clock
        self._refusal_s = self._refusal_reported_s = -math.inf
        self._refusals_logged = 0
        self._closed_counters = self._closed_deadline = None   # the last configuration's, kept after cleanup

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
        self.gate = CommanderGate(self, lambda: self.lock, lambda: self.diagnostics.publish(advance=False))
        self._autostart(DriverParameterError)

    # --- lifecycle ---
    def _configure(self):
        """Parameters, interface, core and the loop's timers; raises DriverParameterError on a bad value."""
        p = {name: self.get_parameter(name).value for name in self._parameter_names}
        rate = p["control_rate_hz"]
        try:
            if p["publish_clock"] and self.get_parameter("use_sim_time").value:
                raise ValueError("parameter use_sim_time = true with publish_clock = true: the plant publishes "
                                 "/clock and cannot follow it; expected use_sim_time false (or publish_clock "
                                 "false to follow another clock)")
            if not (math.isfinite(rate) and rate > 0):
                raise ValueError(f"parameter control_rate_hz = {rate}: expected > 0 Hz")
            if p["feed_every_samples"] < 1:
                raise ValueError(f"parameter feed_every_samples = {p['feed_every_samples']}: expected >= 1")
            config = DriverConfig(p["mode"], 1.0 / rate, p["lockstep_timeout_s"], p["lockstep_max_speed"],
                                  p["max_samples"], p["command_timeout_periods"], p["slew_limit_v_per_s"],
                                  p["max_horizon_periods"], p["max_prediction_speed_deviation_pct"],
                                  p["probe_limit_um"], p["commander"], self.get_namespace())
            check_mode(config.mode, self.interface_class)
            hw = build_interface(self.interface_class, {k: p[k] for k in self._interface_names}, config.period_s,
                                 config.mode == "realtime")
            try:
                core = DriverCore(hw, config, self._emit)
            except ValueError:
                hw.close({})
                raise
        except ValueError as exc:
            raise DriverParameterError(str(exc)) from None
        self.feed_every, self.clock_every = p["feed_every_samples"], p["clock_every_samples"]
        self.hardware, self.core = hw, core
        self.machining = MachiningParameters(
            knife_count=len(p.get("knife_radii_mm", ())), knife_radii_mm=list(p.get("knife_radii_mm", ())),
            spindle_speed_rpm=float(p.get("rpm", 0.0)), feed_speed_mm_s=float(p.get("feed_speed_mm_s", 0.0)))
        if hasattr(hw, "on_profile"):
            hw.on_profile, hw.on_cut_failed = self._publish_profile, self.get_logger().error
        self._diag_base = (time.monotonic(), 0)
        if config.mode == "realtime":
            # A worker holding the GIL would delay the loop by up to the 5 ms default switch interval.
            SwitchInterval.hold(config.period_s / 5)
            self._holds_switch_interval = True
            self._loop_timers = [self.create_timer(config.period_s, self._on_realtime_tick)]
        else:   # starts the loop once a controller listens; afterwards only catches missed answers
            period = min(config.lockstep_timeout_s / 2, 0.05)
            self._loop_timers = [self.create_timer(period, self._on_lockstep_watchdog)]

    def _release_configuration(self):
        """Back to unconfigured: no loop, no interface (closed with the driver's counters)."""
        for timer in self._loop_timers:
            self.destroy_timer(timer)
        self._loop_timers = []
        if self._holds_switch_interval:
            SwitchInterval.release()
            self._holds_switch_interval = False
        core, self.core = self.core, None
        if core is not None:
            self._ignored += core.ignored_commands
            self._closed_counters = {**core.counters(), "profiles_published": self.profiles_published}
            self._closed_deadline = core.deadline_counters()
            try:
                core.hw.close(core.deadline_counters())
            except OSError as exc:
                self.get_logger().error(f"{type(core.hw).__name__} close: {exc}")
        self.hardware = None

    def _arm(self):
        """Activate: the core arms from a clean buffer; the refused-sender state is cleared."""
        self.core.arm()
        self.gate.clear()

    @property
    def _armed(self) -> bool:
        return self.core is not None and self.core.armed

    @_armed.setter
    def _armed(self, value: bool) -> None:
        if not value and self.core is not None:
            self.core.disarm()

    def _state_label(self) -> str:
        return "active" if self._armed else ("inactive" if self.core is not None else "unconfigured")

    # --- the transport ---
    def _emit(self, s, late: bool) -> None:
        r, n = s.reading, s.index
        st = stamp(r.time_s)
        if self.clock_pub is not None and n % self.clock_every == 0:
            self._clock_stamp = st
            self.clock_pub.publish(Clock(clock=st))     # before the sample: its stamp is already "now"
        self.sample_pub.publish(SpindleSample(
            header=Header(stamp=st, frame_id=frames.SENSOR), sample_index=n, period_s=self.core.period_s,
            encoder_count=r.encoder_count, revolution=r.revolution, index_seen=r.index_seen,
            angle_rad=r.angle_rad, eddy_a_um=r.eddy_a_um, eddy_b_um=r.eddy_b_um, eddy_a_sub_um=r.eddy_a_sub_um,
            eddy_b_sub_um=r.eddy_b_sub_um, spindle_speed_rpm=r.spindle_speed_rpm,
            applied_voltage_b_v=r.applied_voltage_b_v, applied_voltage_d_v=r.applied_voltage_d_v,
            applied_source=s.applied_source, applied_command_index=s.applied_command_index, commander=s.commander))
        if r.feed is not None and n % self.feed_every == 0:
            f = r.feed
            self.feed_pub.publish(FeedSample(
                header=Header(stamp=st, frame_id=frames.WORKPIECE), sample_index=n, position_counts=f.position_counts,
                position_mm=f.position_mm, speed_mm_s=f.speed_mm_s, mm_per_count=f.mm_per_count))

    def _publish_profile(self, profile, time_s: float):
        msg = profile_message(profile, time_s, self.machining)
        self.surface_pub.publish(msg)
        self.quality_pub.publish(quality_message(profile, msg.header, self.machining,
                                                 self.hardware.recorder.revs_per_profile))
        self.profiles_published += 1

    def _on_command(self, msg: ActuatorCommand):
        if self.core is None:
            self._ignored += 1             # unconfigured: no interface
            return
        if not self.gate.obeys(msg):
            return                         # never applied, counted per claimed sender
        # Non-finite voltages or horizons: refused by the buffer (the envelope); beyond the rated range the
        # core clamps and counts them.
        verdict = self.core.offer(msg.sample_index, msg.voltage_b_v, msg.voltage_d_v, msg.horizon_voltage_b_v,
                                  msg.horizon_voltage_d_v, msg.speed_rpm)
        if verdict == "refused":
            self._refusal_s = time.monotonic()
            if self._refusals_logged < 10:
                self._refusals_logged += 1
                self.get_logger().warning(f"from {msg.commander}: {self.buffer.last_refusal}")
            if time.monotonic() - self._refusal_reported_s > DIAGNOSTICS_PERIOD_S:
                self._refusal_reported_s = time.monotonic()
                self.diagnostics.publish(advance=False)   # at once (at most once a report period)

    def _take_waiting_commands(self):
        """Handle the commands already delivered to the subscription, oldest first, until one answers."""
        sub, core, n = self._command_sub, self.core, self.core.sample_index
        while core.sample_index == n and not core.answered:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            self._on_command(taken[0])

    # --- the clocks ---
    def _on_lockstep_watchdog(self):
        if (core := self.core) is not None:        # a tick already dispatched when cleanup destroyed the timer
            core.lockstep_tick(lambda: self.sample_pub.get_subscription_count() > 0 and
                               self.count_publishers(contract.ACTUATOR_COMMAND) > 0, self._take_waiting_commands)

    def _on_realtime_tick(self):
        if (core := self.core) is None:
            return
        started = core.started
        behind = core.realtime_tick()
        if not started and core.started:
            self._diag_base = (time.monotonic(), self.samples_published - 1)   # the window starts with sample 0
        if behind > 1:
            self.get_logger().debug(f"{behind} periods behind the clock at sample {self.sample_index}")

    # --- what the core knows, as the node's attributes ---
    machine = property(lambda self: getattr(self.hardware, "machine", None))
    _cutter = property(lambda self: getattr(self.hardware, "_cutter", None))
    buffer = property(lambda self: self.core.buffer)
    lock = property(lambda self: self.core.lock if self.core is not None else None)
    mode = property(lambda self: self.core.mode)
    period_s = property(lambda self: self.core.period_s)
    finished = property(lambda self: self.core is not None and self.core.finished)
    sample_index = property(lambda self: self.core.sample_index)
    samples_published = property(lambda self: self.core.samples_published if self.core is not None else 0)
    missed = property(lambda self: self.core.missed)
    stale_commands = property(lambda self: self.core.stale_commands)
    skipped_samples = property(lambda self: self.core.skipped_samples)
    ignored_commands = property(lambda self: self._ignored + (self.core.ignored_commands if self.core else 0))
    safe_stops = property(lambda self: self.core.buffer.watchdog_trips,
                          doc="Times the actuators fell to 0 V for lack of a usable command (driver watchdog trips).")

    def deadline_counters(self) -> dict:
        """The running configuration's deadline counters; after cleanup or destroy_node, the last one's."""
        return self.core.deadline_counters() if self.core is not None else dict(self._closed_deadline or {})

    def counters(self) -> dict:
        """Every driver counter (as on /diagnostics); after cleanup or destroy_node, the last configuration's."""
        if self.core is None:
            return dict(self._closed_counters or {})
        return {**self.core.counters(), "profiles_published": self.profiles_published}

    def destroy_node(self):
        if self.core is not None:
            self.core.disarm()
        self._release_configuration()
        return super().destroy_node()

    def _judge(self, advance: bool):
        """The driver's status on /diagnostics; ``advance``: the 1 Hz report, which starts a new rate window."""
        now = time.monotonic()
        t0, samples0 = self._diag_base
        if advance:
            self._diag_base = (now, self.samples_published)
        rate_hz = (self.samples_published - samples0) / max(now - t0, 1e-6)
        return judge_driver(self.core, state=self._state_label(), ignored_commands=self.ignored_commands,
                            rate_hz=rate_hz, finished=self.finished, now_s=now, refusal_s=self._refusal_s,
                            intrusion_s=self.gate.intrusion_s)

    def _report_stamp(self):
        """Reports in plant time while the plant publishes /clock (its last value), else the node's clock."""
        return self._clock_stamp if self.publish_clock else self.get_clock().now().to_msg()


def main(argv=None) -> int:
    return run_node(SpindlePlantNode, argv)


if __name__ == "__main__":
    sys.exit(main())
