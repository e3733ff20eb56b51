"""lqg_controller: the encoder-synchronised LQG controller (chapter 7) as a thin ROS shell.

Subscribes SpindleSample and RunoutReference (transient local: a restarted controller gets the last one),
answers every sample with an ActuatorCommand, publishes ControllerStatus at about 10 Hz, serves the Identify
action ``spindle/identify`` and reports "lqg_controller: control" on /diagnostics.  The work is in ROS-free
cores: ``controller.SpindleController`` (the loop), ``identification_job.IdentificationJob`` (Identify and the
knowledge base), ``live_change.LiveChangeQueue`` (``ros2 param set`` of voltage_limit_v, slew_limit_v_per_s,
learning_gain; every other parameter is refused while configured), ``plant_clock.PlantClock`` (watchdog_clock),
``output_limit.ramp_to_zero``, ``reference_sources``, ``applied_reports`` and ``controller_report``.

Lifecycle (rclpy.lifecycle): configure reads the parameters and builds the core, activate arms it.  Whenever it
is not active it still answers every sample, with 0 V reached from the last voltage through the slew limit (the
ramp's rest, then 0 V, in the horizon).  Deactivate holds the core in a fault, so activate restarts the loop as a
re-arm does (from 0 V, index re-acquired).  ``autostart`` (default true) configures and activates in the
constructor, where a bad parameter is a ValueError (one line, exit 2).  Identify is refused unless active.

Real time: when samples queue up (this process was late), the callback takes every waiting one: the
estimator takes each in order, only the newest is answered.  rclpy has no public "take"; the subscription
handle's ``take_message`` is what rclpy's own executors call.  With a real-time plant the identification's
fit runs in a worker thread (0 V answered meanwhile); with a lock-step plant (which waits) in the callback.
"""
import array
import os
import sys
import time

import numpy as np
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rcl_interfaces.srv import GetParameters
from rclpy.action import ActionServer, CancelResponse
from rclpy.lifecycle import LifecycleNode
from rclpy.task import Future
from std_msgs.msg import Header

from planer_msgs.action import Identify
from planer_msgs.msg import ActuatorCommand, ControllerStatus, RunoutReference, SpindleSample
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription, fully_qualified, publisher_names
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import run_node

from .applied_reports import AppliedReportMonitor
from .controller import LIVE_PARAMETERS, ControllerConfig, ControllerConfigError, Mode, Sample, SpindleController
from .controller_report import ControllerReport, NodeView
from .identification_job import IdentificationJob, Phase
from .live_change import LiveChangeQueue
from .node_parameters import config_fields, declare_parameters
from .output_limit import ramp_to_zero
from .plant_clock import PlantClock
from .reference_sources import WAIT, ReferenceSources
from .ros_conversions import reference_from_msg, status_to_msg

GRAPH_POLL_S = 0.1           # how often rivals on the command topic and waiting references are looked at
PLANT_CLOCK_POLL_S = 0.1     # how often the sample publishers are looked up (watchdog_clock 'plant')
MAX_CATCH_UP = 1000          # samples taken at once when the controller is behind
DIAGNOSTIC_TASK = "control"  # status name "lqg_controller: control"
SHUTDOWN = "identification not finished: lqg_controller is shutting down"


class LqgControllerNode(ManagedCallbacks, LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("lqg_controller", **kwargs)
        self.autostart, allowed = declare_parameters(self)
        self.controller = None           # built by configure, dropped by cleanup
        self._idle_u = 0.0               # the last voltage answered while not active (ramped to 0 V)
        self._config_timers = []         # timers that need the configuration (watchdog, plant clock)
        self._latest_reference = None    # newest reference message, offered to the controller at configure
        self.commands, self.caught_up = 0, 0   # samples answered; taken while behind (no answer)
        self.job = IdentificationJob()
        self._plant_clock = None         # PlantClock, from configure
        self._mode_clients, self._mode_asked = {}, set()   # per sample publisher: GetParameters client, asked
        self.name = self.get_fully_qualified_name()
        self.rivals = []                 # other publishers on the command topic
        self.driver_commander = ""       # whom the driver obeys, from the latest sample
        self._sources = ReferenceSources(allowed, contract.RUNOUT_REFERENCE)
        self._pending_refs = []          # (reference, first seen) waiting for its publisher on the graph
        self._live = None                # LiveChangeQueue, from configure
        self._applied, self._answered = AppliedReportMonitor(), (None, None)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.cmd_pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.status_pub = self.create_publisher(ControllerStatus, contract.CONTROLLER_STATUS, contract.RESULTS)
        self._sample_sub, self._samples_from = first_source_subscription(      # one driver (first_source.py)
            self, SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM,
            on_problem=lambda: self.diagnostics.publish(advance=False))
        self.create_subscription(RunoutReference, contract.RUNOUT_REFERENCE, self._on_reference, contract.LATCHED)
        self.create_timer(0.1, self._publish_status)
        self._last_sample_s = None       # monotonic time of the newest sample
        self._last_stamp = None
        self._report = ControllerReport()
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, diag.SPINDLE_HARDWARE_ID, self._judge)
        self.create_timer(GRAPH_POLL_S, self._poll_graph)
        self._identify_server = ActionServer(self, Identify, contract.IDENTIFY_ACTION, self._execute_identify,
                                             cancel_callback=self._cancel_identify)
        self._autostart()

    @property
    def refused_reference_sources(self) -> dict:
        return self._sources.refused

    @property
    def _wall_watchdog(self) -> bool:
        return self._plant_clock is not None and self._plant_clock.wall_watchdog

    @property
    def _plant_modes(self) -> dict:
        return self._plant_clock.modes if self._plant_clock is not None else {}

    def _param(self, name: str):
        return self.get_parameter(name).value

    # --- lifecycle ---
    def _configure(self):
        """Parameters, controller core, knowledge base and its gains; raises ValueError on a bad value."""
        fields = config_fields(self._param)
        clock = PlantClock(self._param("watchdog_clock"))
        cfg = ControllerConfig(**fields)      # ControllerConfigError is a ValueError
        controller = SpindleController(cfg)
        kb_path = self._param("knowledge_base_path")
        self.job.configure(controller, kb_path, self._param("cutterhead_mass_g"), self._param("rpm"))
        if kb_path and not os.path.exists(kb_path):
            self.get_logger().info(f"no knowledge base at {kb_path} yet: it is written after the first "
                                   "identification (Identify)")
        self._plant_clock, self._period_s = clock, cfg.control_period_s
        self._applied, self._answered = AppliedReportMonitor(), (None, None)   # the driver's applied reports
        self._live = LiveChangeQueue(controller)
        self.controller = controller
        # the watchdog looks 5 times per stall window: every period without a horizon, every 60 with H = 300
        self._config_timers = [self.create_timer(self._period_s * max(1, cfg.stall_periods // 5), self._on_watchdog)]
        if clock.follows_plant:
            self._config_timers.append(self.create_timer(PLANT_CLOCK_POLL_S, self._follow_plant_clock))
        if self._latest_reference is not None:
            self._on_reference(self._latest_reference)

    def _release_configuration(self):
        """Back to unconfigured: no controller, no configuration timers, no plant-clock clients."""
        for timer in self._config_timers:
            self.destroy_timer(timer)
        for client in self._mode_clients.values():
            self.destroy_client(client)
        self._config_timers, self._mode_clients, self._mode_asked = [], {}, set()
        self._plant_clock = self._live = self.controller = None
        self._pending_refs = []
        self.job.release()

    def _disarm(self, why: str):
        """Stop commanding (0 V through the slew limit from the last voltage); a waiting identification is
        refused.  The core is held in a fault, so the next activation restarts it as a re-arm does."""
        ctl = self.controller
        if self._armed and ctl is not None:
            self._idle_u = float(ctl.status().last_voltage_v)
        self._armed = False
        if ctl is None:
            return
        if self.job.phase is Phase.WAITING:
            self.job.end(f"identification refused: lqg_controller {why}")
        if ctl.mode is not Mode.FAULT:
            ctl.hold_fault(f"lqg_controller {why}")
        self.job.sweep_stopped(ctl)

    def _arm(self):
        """Activate: any fault, latched or held by deactivate, cleared: loop from 0 V, index re-acquired."""
        self.controller.reset_fault()
        self._report.rearm()

    # --- samples ---
    def _on_sample(self, s: SpindleSample):
        self._handle([s] + self._take_waiting())

    def _handle(self, batch: list):
        """Samples in arrival order: the estimator takes each, only the newest is answered."""
        if self._armed:
            for older in batch[:-1]:
                self._process(older, answer=False)
                self.caught_up += 1
            self._process(batch[-1], answer=True)
            return
        self.caught_up += len(batch) - 1
        s = batch[-1]
        self.driver_commander = s.commander
        if self.controller is not None:
            self.job.install_fitted(self.controller)   # dropped by the core (not identifying): answered
        step_v = self._param("slew_limit_v_per_s") / self._param("control_rate_hz")
        self._idle_u, horizon = ramp_to_zero(self._idle_u, step_v, self._param("horizon_samples"))
        self._publish_command(s, -self._idle_u, self._idle_u, False, s.spindle_speed_rpm, horizon)
        self._last_stamp, self._last_sample_s = s.header.stamp, time.monotonic()

    def _publish_command(self, s: SpindleSample, b_v: float, d_v: float, saturated: bool, speed_rpm: float,
                         horizon=None):
        """The command answering ``s``; the horizon (of u = V_D = -V_B: an array or a list), if any."""
        msg = ActuatorCommand(header=Header(stamp=s.header.stamp, frame_id=frames.ACTUATOR),
                              sample_index=s.sample_index, voltage_b_v=b_v, voltage_d_v=d_v,
                              saturated=saturated, commander=self.name, speed_rpm=speed_rpm)
        if isinstance(horizon, np.ndarray):          # array.array: taken as is, not checked value by value
            msg.horizon_voltage_d_v = array.array("d", horizon.tobytes())
            msg.horizon_voltage_b_v = array.array("d", np.negative(horizon).tobytes())
        elif horizon is not None:
            msg.horizon_voltage_d_v, msg.horizon_voltage_b_v = horizon, [-h for h in horizon]
        self.cmd_pub.publish(msg)
        self.commands += 1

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

    def _process(self, s: SpindleSample, answer: bool):
        ctl = self.controller
        self._live.apply_pending()
        self.job.before_sample(ctl, self._period_s)
        if not self._plant_clock.modes and self._plant_clock.follows_plant:
            self._follow_plant_clock()    # the first sample: look the publisher up now, not at the next poll
        self.driver_commander = s.commander
        if s.commander and s.commander != self.name:
            ctl.hold_fault(f"not in charge: the driver obeys {s.commander}")
        sub_a, sub_b = (s.eddy_a_sub_um, s.eddy_b_sub_um) if len(s.eddy_a_sub_um) else (None, None)
        applied = 0.5 * (s.applied_voltage_d_v - s.applied_voltage_b_v)
        trusted = self._applied.trusted
        if self._applied.judge(s.sample_index, s.applied_command_index, s.applied_source, applied,
                               *self._answered) != trusted:
            self._applied_reports_changed()
        cmd = ctl.update(Sample(s.sample_index, s.encoder_count, s.index_seen, s.eddy_a_um, s.eddy_b_um,
                                s.spindle_speed_rpm, time.monotonic(), applied if self._applied.trusted else None,
                                sub_a, sub_b), answer)
        if answer:
            self._publish_command(s, cmd.voltage_b_v, cmd.voltage_d_v, cmd.saturated, cmd.speed_rpm, cmd.horizon_u_v)
            self._answered = (s.sample_index, cmd.voltage_d_v)
        self._last_stamp, self._last_sample_s = s.header.stamp, time.monotonic()
        self._report_fault_at_once()
        self.job.after_sample(ctl, s.spindle_speed_rpm, threaded=self._wall_watchdog)

    def _applied_reports_changed(self):
        """The driver's applied-voltage reports stopped (or started again) following the answered samples."""
        if self._applied.report:
            self.get_logger().error(self._applied.report)
        else:
            self.get_logger().info("the driver reports the applied voltages again: the estimator takes them")
        self.diagnostics.publish(advance=False)

    def _on_watchdog(self):
        if self._armed and self._wall_watchdog and (waiting := self._take_waiting()):
            # samples that queued while this process did not run (the executor may call this timer first):
            # the stream is alive, so they are handled before the gap is judged
            self._handle(waiting)
        if self._armed and self._wall_watchdog and self.controller.watchdog(time.monotonic()):
            # fault: every answer carries 0 V until the core re-arms (or for good with rearm 0)
            self._report_fault_at_once()
            self.job.sweep_stopped(self.controller)

    def _follow_plant_clock(self):
        """watchdog_clock 'plant': ask each sample publisher for its 'mode' parameter (``PlantClock`` decides)."""
        pubs = {(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(contract.SPINDLE_SAMPLE)}
        for key in self._plant_clock.publishers(pubs, time.monotonic()):
            if key in self._mode_clients:
                self.destroy_client(self._mode_clients.pop(key))
            self._mode_asked.discard(key)
        for key in self._plant_clock.unanswered():
            client = self._mode_clients.get(key)
            if client is None:
                client = self._mode_clients[key] = self.create_client(
                    GetParameters, f"{fully_qualified(*key)}/get_parameters")
            if key not in self._mode_asked and client.service_is_ready():
                self._mode_asked.add(key)
                future = client.call_async(GetParameters.Request(names=["mode"]))
                future.add_done_callback(lambda f, key=key: self._on_plant_mode(key, f))

    def _on_plant_mode(self, key, future):
        if self._plant_clock is None or future.cancelled() or future.exception() is not None:
            return
        values = future.result().values
        mode = values[0].string_value if values and values[0].type == ParameterType.PARAMETER_STRING else ""
        self._plant_clock.answered(key, mode, time.monotonic())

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
            self._live.submit(**changes)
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

        def feedback(phase, progress, samples):
            goal_handle.publish_feedback(Identify.Feedback(phase=int(phase), phase_name=phase.label,
                                                           progress=progress, samples=samples))
        refusal = None if self._armed else (f"identification refused: lqg_controller is {self._state_label()}, "
                                            "not active (lifecycle: configure and activate it first)")
        self.job.request(done.set_result, feedback, refusal, g.sweep_amplitude_v, g.sweep_duration_s,
                         g.sweep_max_hz, handled=self.commands + self.caught_up)
        outcome = await done
        result = Identify.Result(success=outcome.success, message=outcome.message, fit_pct=outcome.fit_pct,
                                 model_order=outcome.model_order,
                                 gain_revision=self.controller.status().gain_revision if self.controller else 0)
        if outcome.canceled and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        elif outcome.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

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

    def _report_fault_at_once(self):
        """A fault is on /diagnostics at once, not at the next 1 Hz report (once per fault)."""
        if self._report.fault_news(self.controller.mode):
            self.diagnostics.publish(advance=False)

    def _judge(self, advance: bool = True):
        """The controller's status on /diagnostics (``ControllerReport``); ``advance``: the 1 Hz report."""
        since = None if self._last_sample_s is None else time.monotonic() - self._last_sample_s
        view = NodeView(self.commands, self.caught_up, since, self._wall_watchdog,
                        1.0 / self._period_s if self.controller is not None else 0.0, tuple(self.rivals),
                        self.driver_commander, (self._applied.report, self._samples_from.problem),
                        self._applied.trusted, self.job.state(self.controller))
        if not self._armed:
            return self._report.inactive(self._state_label(), self._idle_u, view)
        return self._report.judge(self.controller.status(), view, self.controller.identification_message, advance)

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
