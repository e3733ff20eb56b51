"""lqg_controller: the encoder-synchronised LQG controller (chapter 7) as a thin ROS shell.

Subscribes SpindleSample and RunoutReference (transient local: a restarted controller gets the last one),
answers every sample with an ActuatorCommand, publishes ControllerStatus at about 10 Hz, serves the Identify
action ``spindle/identify`` and reports "lqg_controller: control" on /diagnostics.  The work is in ROS-free
cores: ``control_loop.ControlLoop`` (around each sample: armed or the 0 V ramp, catch-up, live changes,
applied reports, the core ``SpindleController``), ``identification_job.IdentificationJob`` (Identify, the
knowledge base), ``plant_clock.PlantClock`` (watchdog_clock; ``mode_probe`` asks the plant), ``reference_sources``
and ``controller_report``; the parameters are declared in ``node_parameters``.  Run-time changes (``ros2 param
set``): voltage_limit_v, slew_limit_v_per_s and learning_gain, applied at the next sample; every other one is
refused while configured.

Lifecycle (rclpy.lifecycle): configure reads the parameters and builds the core, activate arms it; not active,
every sample is still answered (0 V through the slew limit).  ``autostart`` (default true) configures and
activates in the constructor, where a bad parameter is a ValueError (one line, exit 2).  Identify is refused
unless active.  When samples queue up (this process was late), the callback takes every waiting one (the
estimator takes each, only the newest is answered); rclpy has no public "take", so the subscription handle's
``take_message`` is used, as rclpy's own executors do.
"""
import os
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse
from rclpy.lifecycle import LifecycleNode
from rclpy.task import Future

from planer_msgs.action import Identify
from planer_msgs.msg import ActuatorCommand, ControllerStatus, RunoutReference, SpindleSample
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription, publisher_names
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import run_node

from .control_loop import ControlLoop
from .controller import LIVE_PARAMETERS, ControllerConfig, ControllerConfigError, SpindleController
from .identification_job import IdentificationJob
from .mode_probe import ModeProbe
from .node_parameters import config_fields, declare_parameters
from .plant_clock import PlantClock
from .reference_sources import WAIT, ReferenceSources
from .ros_conversions import (command_to_msg, identify_feedback, identify_result, incoming_from_msg,
                              reference_from_msg, status_to_msg)

GRAPH_POLL_S = 0.1           # how often rivals on the command topic and waiting references are looked at
PLANT_CLOCK_POLL_S = 0.1     # how often the sample publishers are looked up (watchdog_clock 'plant')
MAX_CATCH_UP = 1000          # samples taken at once when the controller is behind
DIAGNOSTIC_TASK = "control"  # status name "lqg_controller: control"
SHUTDOWN = "identification not finished: lqg_controller is shutting down"


class LqgControllerNode(ManagedCallbacks, LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("lqg_controller", **kwargs)
        self.autostart, allowed = declare_parameters(self)
        self.name = self.get_fully_qualified_name()
        self.job = IdentificationJob()
        self.loop = ControlLoop(self.name, self.job, self._on_loop_event)
        self._config_timers = []         # timers that need the configuration (watchdog, plant clock)
        self._latest_reference = None    # newest reference message, offered to the controller at configure
        self._probe = None               # ModeProbe (watchdog_clock 'plant'), from configure
        self.rivals = []                 # other publishers on the command topic
        self._sources = ReferenceSources(allowed, contract.RUNOUT_REFERENCE)
        self._pending_refs = []          # (reference, first seen) waiting for its publisher on the graph
        self._last_stamp = None          # of the newest sample (the status's stamp)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.cmd_pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.status_pub = self.create_publisher(ControllerStatus, contract.CONTROLLER_STATUS, contract.RESULTS)
        self._sample_sub, self._samples_from = first_source_subscription(      # one driver (first_source.py)
            self, SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM,
            on_problem=lambda: self.diagnostics.publish(advance=False))
        self.create_subscription(RunoutReference, contract.RUNOUT_REFERENCE, self._on_reference, contract.LATCHED)
        self.create_timer(0.1, self._publish_status)
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, diag.SPINDLE_HARDWARE_ID, self._judge)
        self.create_timer(GRAPH_POLL_S, self._poll_graph)
        self._identify_server = ActionServer(self, Identify, contract.IDENTIFY_ACTION, self._execute_identify,
                                             cancel_callback=self._cancel_identify)
        self._autostart()

    controller = property(lambda self: self.loop.controller)
    commands = property(lambda self: self.loop.commands)
    caught_up = property(lambda self: self.loop.caught_up)
    driver_commander = property(lambda self: self.loop.driver_commander)
    refused_reference_sources = property(lambda self: self._sources.refused)
    _applied = property(lambda self: self.loop.applied)
    _last_sample_s = property(lambda self: self.loop.last_sample_s)
    _wall_watchdog = property(lambda self: self.loop.clock is not None and self.loop.clock.wall_watchdog)
    _plant_modes = property(lambda self: self.loop.clock.modes if self.loop.clock is not None else {})

    @property
    def _armed(self) -> bool:
        return self.loop.armed

    @_armed.setter
    def _armed(self, armed: bool) -> None:      # ManagedCallbacks arms and disarms through this
        self.loop.armed = armed

    def _param(self, name: str):
        return self.get_parameter(name).value

    # --- lifecycle ---
    def _configure(self):
        """Parameters, controller core, knowledge base and its gains; raises ValueError on a bad value."""
        fields = config_fields(self._param)
        clock = PlantClock(self._param("watchdog_clock"))
        controller = SpindleController(cfg := ControllerConfig(**fields))   # ControllerConfigError: a ValueError
        kb_path = self._param("knowledge_base_path")
        self.job.configure(controller, kb_path, self._param("cutterhead_mass_g"), self._param("rpm"))
        if kb_path and not os.path.exists(kb_path):
            self.get_logger().info(f"no knowledge base at {kb_path} yet: it is written after the first "
                                   "identification (Identify)")
        self.loop.configure(controller, clock)
        # the watchdog looks 5 times per stall window: every period without a horizon, every 60 with H = 300
        period_s = cfg.control_period_s * max(1, cfg.stall_periods // 5)
        self._config_timers = [self.create_timer(period_s, self._on_watchdog)]
        if clock.follows_plant:
            self._probe = ModeProbe(self, contract.SPINDLE_SAMPLE, clock)
            self._config_timers.append(self.create_timer(PLANT_CLOCK_POLL_S, self._probe.poll))
        if self._latest_reference is not None:
            self._on_reference(self._latest_reference)

    def _release_configuration(self):
        """Back to unconfigured: no controller, no configuration timers, no plant-clock clients."""
        for timer in self._config_timers:
            self.destroy_timer(timer)
        if self._probe is not None:
            self._probe.destroy()
        self._config_timers, self._probe, self._pending_refs = [], None, []
        self.loop.release()
        self.job.release()

    def _disarm(self, why: str):
        self.loop.disarm(why)     # 0 V from now on; the core held in a fault until activate

    def _arm(self):
        self.loop.arm()

    # --- samples ---
    def _on_sample(self, s: SpindleSample):
        self._handle([s] + self._take_waiting())

    def _handle(self, batch: list):
        """Samples in arrival order: the loop takes each, only the newest is answered."""
        p = self._param       # the 0 V ramp's step and horizon, read only when not active
        idle = (1.0, 0) if self._armed else (p("slew_limit_v_per_s") / p("control_rate_hz"), p("horizon_samples"))
        cmd = self.loop.handle([incoming_from_msg(s) for s in batch], *idle)
        self.cmd_pub.publish(command_to_msg(cmd, batch[-1], self.name))
        self._last_stamp = batch[-1].header.stamp

    def _take_waiting(self) -> list:
        """Samples already queued behind the one being handled (empty when the controller keeps up)."""
        sub, out = self._sample_sub, []
        while len(out) < MAX_CATCH_UP:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                break
            if self._samples_from.accept(*taken):
                out.append(taken[0])
        return out

    def _on_loop_event(self, event: str):
        if event == "publishers":
            self._probe.poll()            # the first sample: look the publisher up now, not at the next poll
            return
        if event == "applied":            # the driver's applied-voltage reports stopped (or started) following
            if self._applied.report:
                self.get_logger().error(self._applied.report)
            else:
                self.get_logger().info("the driver reports the applied voltages again: the estimator takes them")
        self.diagnostics.publish(advance=False)

    def _on_watchdog(self):
        if self.loop.watching and (waiting := self._take_waiting()):
            # samples that queued while this process did not run (the executor may call this timer first):
            # the stream is alive, so they are handled before the gap is judged
            self._handle(waiting)
        self.loop.watchdog(time.monotonic())   # a fault: every answer carries 0 V until the core re-arms

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time parameter changes: only LIVE_PARAMETERS, validated by the core, applied at the next sample.
        The descriptor ranges are checked by rclpy before this; unconfigured, all are read at configure."""
        changes = {p.name: p.value for p in params}
        if self.controller is None:
            return SetParametersResult(successful=True)
        fixed = sorted(n for n in changes if n not in LIVE_PARAMETERS)
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"lqg_controller: {', '.join(fixed)} read at start only (restart the node); "
                f"changeable while running: {', '.join(LIVE_PARAMETERS)}"))
        try:
            self.loop.live.submit(**changes)
        except ControllerConfigError as exc:
            return SetParametersResult(successful=False, reason=f"lqg_controller: refused, {exc}")
        return SetParametersResult(successful=True)

    # --- one commander, known reference sources ---
    def _poll_graph(self):
        """Other publishers on the command topic (reported in the status; a fault once the driver obeys one),
        and references that waited for their publisher to appear on the graph."""
        rivals = sorted(publisher_names(self, contract.ACTUATOR_COMMAND) - {self.name})
        if rivals != self.rivals and rivals:
            self.get_logger().error(f"rival commander(s) on {contract.ACTUATOR_COMMAND}: {', '.join(rivals)}")
        self.rivals = rivals
        self.job.watch(self.commands + self.caught_up)
        if self._pending_refs:
            waiting, self._pending_refs = self._pending_refs, []
            for msg, since in waiting:
                self._on_reference(msg, since)

    def _on_reference(self, msg: RunoutReference, since: float | None = None):
        if since is None and (self._latest_reference is None or msg.revision >= self._latest_reference.revision):
            self._latest_reference = msg
        if self.controller is None:
            return                     # unconfigured: offered to the controller at configure
        since = time.monotonic() if since is None else since
        problem = self._sources.problem(msg.publisher, publisher_names(self, contract.RUNOUT_REFERENCE),
                                        time.monotonic() - since)
        if problem == WAIT:
            self._pending_refs.append((msg, since))    # discovery can lag the latched message: look again
            return
        if problem is not None:
            count = self._sources.count_refusal(msg.publisher)
            return self._refuse(f"reference revision {msg.revision} refused: {problem} ({count} from it so far)")
        try:
            reference = reference_from_msg(msg)
        except ValueError as exc:
            return self._refuse(f"reference revision {msg.revision}: {exc}")
        try:
            self.controller.set_reference(reference)   # counts and records its own refusals
        except ValueError as exc:
            self.get_logger().warning(f"reference revision {msg.revision} refused: {exc}")

    def _refuse(self, reason: str):
        self.controller.refuse_reference(reason)
        self.get_logger().warning(reason)

    # --- the Identify action (forwarded to self.job) ---
    async def _execute_identify(self, goal_handle):
        g, done = goal_handle.request, Future()
        refusal = None if self._armed else (f"identification refused: lqg_controller is {self._state_label()}, "
                                            "not active (lifecycle: configure and activate it first)")
        feedback = lambda *f: goal_handle.publish_feedback(identify_feedback(*f))  # noqa: E731
        self.job.request(done.set_result, feedback, refusal, g.sweep_amplitude_v, g.sweep_duration_s,
                         g.sweep_max_hz, handled=self.commands + self.caught_up)
        outcome = await done
        if outcome.canceled and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif outcome.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return identify_result(outcome, self.controller.status().gain_revision if self.controller else 0)

    def _cancel_identify(self, goal_handle):
        self.job.cancel(self.controller)
        return CancelResponse.ACCEPT

    def on_stop(self, spin_once):
        """Before the executor stops (SIGINT/SIGTERM): a running identification is answered."""
        if self.job.busy:
            self.job.end(SHUTDOWN)
            for _ in range(10):
                spin_once(0.02)

    # --- status and diagnostics ---
    def _state_label(self) -> str:
        if self._armed:
            return "active"
        return "inactive" if self.controller is not None else "unconfigured"

    def _publish_status(self):
        if self.controller is None:
            return
        stamp = self._last_stamp if self._last_stamp is not None else self.get_clock().now().to_msg()
        msg = status_to_msg(self.controller.status(), stamp)
        msg.rival_commanders, msg.driver_commander = list(self.rivals), self.driver_commander
        self.status_pub.publish(msg)

    def _judge(self, advance: bool = True):
        """The controller's status on /diagnostics (``ControllerReport``); ``advance``: the 1 Hz report."""
        return self.loop.judge(self.rivals, self._samples_from.problem, self._state_label(), advance)

    def destroy_node(self):
        self.job.end(SHUTDOWN)
        if self._identify_server is not None:
            self._identify_server.destroy()
            self._identify_server = None
        return super().destroy_node()


def main(argv=None) -> int:
    return run_node(LqgControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
