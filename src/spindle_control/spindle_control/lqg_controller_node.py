"""lqg_controller: the encoder-synchronised LQG controller (chapter 7) as a thin ROS shell.

Subscribes SpindleSample and RunoutReference (transient local: a restarted controller gets the
last one), answers every sample with an ActuatorCommand, publishes ControllerStatus at about
10 Hz and serves the Identify action ``spindle/identify`` (sine sweep, N4SID + PEM, order choice,
re-design, stored in the knowledge base; feedback: phase and progress; cancel: sweep aborted, 0 V held).
All science is in ``controller.SpindleController`` and its parts.

Lifecycle (a managed node, rclpy.lifecycle): unconfigured -> configure (parameters read, controller core,
knowledge base and its gains) -> inactive -> activate -> active (the controller commands) -> deactivate ->
inactive -> cleanup -> unconfigured.  Whenever it is not active it still answers every sample, with 0 V reached
from the last voltage through the slew limit (the ramp's rest, then 0 V, in the horizon): a lock-step driver
never waits in vain, and a real-time one never applies an old horizon or holds a voltage.  Deactivate holds the
core in a fault, so activate clears any fault (also one latched by rearm_after_samples 0) and restarts the loop
as a re-arm does: from 0 V, index re-acquired before run-out tracking.  ``autostart`` (read-only, default true)
configures and activates in the constructor, where a bad parameter is still a ValueError (one line, exit 2).
Identify is refused unless active; parameters set while unconfigured are read at configure.

Faults: a stream fault (watchdog, gap, invalid samples) re-arms in the core after
``rearm_after_samples`` good samples (parameter; 0 = latched until deactivate + activate), see supervision.py.
Run-time parameter changes (``ros2 param set``): voltage_limit_v, slew_limit_v_per_s and
learning_gain are applied at the next sample (the learning re-design runs in a short-lived thread
so no sample waits for it); out-of-range values and every other parameter are refused with the
reason, and the running loop keeps its configuration.

Real time: every command carries the command horizon (``horizon_samples``, read-only; the next H
voltages if no measurement arrives, see controller.py), and the voltage the driver reports it applied
(SpindleSample.applied_voltage_*) replaces the one meant.  When samples queue up (this process was
late), the callback takes every waiting one: the estimator is updated with each in order and only
the newest is answered, so no stale sample gets a command.  rclpy has no public "take"; the
subscription handle's ``take_message`` is what rclpy's own executors call.

Identify is an action served by this node: the goal's coroutine waits on the node's own executor while the
samples keep flowing; ``identification_job.IdentificationJob`` does the work around each sample.  With a
real-time plant, N4SID + PEM (a second or more) run in a worker thread on the recorded sweep while the samples
are answered with 0 V, and the model is installed between two samples; with a lock-step plant (which waits)
they run in the callback.

Diagnostics: "lqg_controller: control" on /diagnostics at 1 Hz (diagnostic_updater's conventions), and
at once when the controller enters a fault: mode, samples, the sample rate over the last window against
1 / control period, saturations, dropouts, watchdog trips, the fault and its reason, identification.
The level rules are ``planer_tools.diagnostics.controller_level`` (ERROR in fault, STALE without a
sample for 1 s, WARN while saturating or off rate).
"""
import array
import math
import os
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rcl_interfaces.srv import GetParameters
from rclpy.action import ActionServer, CancelResponse
from rclpy.lifecycle import LifecycleNode
from std_msgs.msg import Header
from rclpy.task import Future

from planer_msgs.msg import ActuatorCommand, ControllerStatus, RunoutReference, SpindleSample
from planer_msgs.action import Identify
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.managed_node import ManagedCallbacks
from planer_tools.node_main import run_node
from planer_tools.graph import first_source_subscription, fully_qualified, publisher_names
from planer_tools.ros_params import declare

from .applied_reports import AppliedReportMonitor
from .controller import LIVE_PARAMETERS, ControllerConfig, ControllerConfigError, Mode, Sample, SpindleController
from .identification_job import IdentificationJob, Phase
from .knowledge_base import KnowledgeBase
from .ros_conversions import reference_from_msg, status_to_msg
from .reference import TABLE_8_7_COUNTS

WATCHDOG_CLOCKS = ("plant", "wall", "none")
DEFAULT_REFERENCE_PUBLISHERS = ("runout_reference", "runout_corrector")
GRAPH_POLL_S = 0.1           # how often rivals on the command topic and waiting references are looked at
REFERENCE_GRAPH_WAIT_S = 1.0  # a reference whose publisher is not on the graph yet waits this long
PLANT_CLOCK_POLL_S = 0.1     # how often the sample publishers are looked up (watchdog_clock 'plant')
PLANT_MODE_WAIT_S = 1.0      # a new sample publisher has this long to say its mode before it counts as real time
MAX_CATCH_UP = 1000          # samples taken at once when the controller is behind
DIAGNOSTIC_TASK = "control"  # status name "lqg_controller: control"


class LqgControllerNode(ManagedCallbacks, LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("lqg_controller", **kwargs)
        self.autostart = declare(self, "autostart", True, "configure and activate at start (false: start "
                                 "unconfigured, answering 0 V until configured and activated)", read_only=True)
        self._declare_parameters()
        self.controller = None           # built by configure, dropped by cleanup
        self.knowledge = None
        self._armed = False              # active: the controller commands; otherwise every sample gets 0 V
        self._idle_u = 0.0               # the last voltage answered while not active (ramped to 0 V)
        self._config_timers = []         # timers that need the configuration (watchdog, plant clock)
        self._latest_reference = None    # newest reference message, offered to the controller at configure
        self.commands = 0
        self.caught_up = 0              # samples taken while behind: estimator update, no answer
        self.finished = False
        self.job = IdentificationJob(self._store_identification, cutterhead_mass_g=0.0)
        self._wall_watchdog = False
        self._plant_modes = {}          # (namespace, name) of each sample publisher -> its 'mode' or None
        self._plant_seen_s = {}         # the same keys -> when the publisher was first seen (monotonic)
        self._mode_clients = {}         # the same keys -> GetParameters client
        self._mode_asked = set()        # keys whose 'mode' was asked for
        self.name = self.get_fully_qualified_name()
        self.rivals = []                 # other publishers on the command topic
        self.driver_commander = ""       # whom the driver obeys, from the latest sample
        self.refused_reference_sources = {}   # claimed publisher -> references refused
        self._pending_refs = []          # (reference, first seen) waiting for its publisher on the graph
        self._live_lock = threading.Lock()
        self._live_limits = {}    # accepted voltage/slew changes not yet applied (merged)
        self._live_change = None  # LiveChanges ready, applied before the next sample (list)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.cmd_pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.status_pub = self.create_publisher(ControllerStatus, contract.CONTROLLER_STATUS, contract.RESULTS)
        self._sample_sub, self._samples_from = first_source_subscription(      # one driver (first_source.py)
            self, SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM,
            on_problem=lambda: self.diagnostics.publish(advance=False))
        self.create_subscription(RunoutReference, contract.RUNOUT_REFERENCE, self._on_reference, contract.LATCHED)
        self.create_timer(0.1, self._publish_status)
        self._last_sample_s = None       # monotonic time of the newest sample
        self._diag_base = (time.monotonic(), 0, 0, 0)   # window start: time, samples handled, saturations, dropouts
        self._diag_fault_sent = False    # the fault was reported at once (again at the next fault)
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, diag.SPINDLE_HARDWARE_ID, self._judge)
        self.create_timer(GRAPH_POLL_S, self._poll_graph)
        self._last_stamp = None
        self._identify_server = ActionServer(self, Identify, contract.IDENTIFY_ACTION, self._execute_identify,
                                             cancel_callback=self._cancel_identify)
        self._autostart()

    def _declare_parameters(self):
        """Every parameter, declared (and type/range checked) at start; ``_configure`` reads them."""
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        defaults = ControllerConfig()
        d("alpha", defaults.alpha, "LQR state weight, Q = alpha I (section 7.3.3)")
        d("beta", defaults.beta, "LQR input weight, R = beta I")
        d("rho", defaults.rho, "process-noise scaling, V = rho F F^T")
        d("gamma", defaults.gamma, "measurement-noise scaling, Z = gamma C C^T")
        d("feedforward", defaults.feedforward, "thesis imbalance feedforward (eq. 7.23-7.25)")
        d("learning", defaults.learning, "harmonic learning of periodic errors")
        d("learning_gain", defaults.learning_gain, "learning gain per revolution, 0..2 (live)",
          float_range=(0.0, 2.0))
        d("slew_limit_v_per_s", defaults.slew_limit_v_per_s, "actuator slew limit [V/s], 1e3..1e7 (live)",
          float_range=(1e3, 1e7))
        d("voltage_limit_v", defaults.voltage_limit_v, "voltage clamp [V], at most 150 (live)",
          float_range=(0.0, 150.0))
        d("watchdog_periods", defaults.watchdog_periods, "no sample for this many periods -> 0 V")
        d("rearm_after_samples", defaults.rearm_after_samples,
          "good consecutive samples after which a stream fault re-arms (0 = stay latched)", int_range=(0, 10_000_000))
        d("knife_positions_counts", list(TABLE_8_7_COUNTS), "encoder count at which each knife is lowest "
          "(the cutterhead's knives: the machine's parameter file shares it with every node)")
        d("control_rate_hz", 1.0 / defaults.control_period_s, "control rate [Hz], 100..20000",
          float_range=(100.0, 20000.0))
        d("horizon_samples", defaults.horizon_samples,
          "command horizon: voltages predicted ahead with each command, so a late command "
          "costs almost nothing (0 = none: the driver holds, then 0 V)", int_range=(0, 1000), read_only=True)
        d("kr", 0.0, "reference feedforward gain K_r (0 = 1 / static gain of the model)")
        d("lag_advance_s", -1.0, "reference advance [s] (negative = the model's measured lag), at most 0.02",
          float_range=(-1.0, 0.02))
        d("knowledge_base_path", "", "YAML knowledge base of gains ('' = none)")
        d("cutterhead_mass_g", 190.0, "cutterhead mass [g], the knowledge-base key", float_range=(0.0, 20000.0))
        d("rpm", 3000.0, "spindle speed [rpm] used to look up the knowledge base at start",
          float_range=(600.0, 6000.0))
        self.allowed_reference_sources = d(
            "reference_publishers", list(DEFAULT_REFERENCE_PUBLISHERS),
            "node names (or fully qualified names) whose references are taken; "
            "a reference must name its publisher and the name must be on the graph", read_only=True)
        d("watchdog_clock", "plant",
          "'plant': follow the sample publisher's 'mode' parameter (lockstep: no wall-clock "
          "watchdog, the plant waits and times out itself; anything else or unknown: 'wall'); "
          "'wall': no sample for watchdog_periods -> 0 V and fault (real time); 'none': off")

    def _param(self, name: str):
        return self.get_parameter(name).value

    # --- lifecycle ---
    def _configure(self):
        """Parameters, controller core, knowledge base and its gains; raises ValueError on a bad value."""
        p = self._param
        cfg = {name: p(name) for name in ("alpha", "beta", "rho", "gamma", "feedforward", "learning",
                                          "learning_gain", "slew_limit_v_per_s", "voltage_limit_v",
                                          "watchdog_periods", "rearm_after_samples",
                                          "horizon_samples")}
        cfg["control_period_s"] = 1.0 / p("control_rate_hz")
        knives = list(p("knife_positions_counts"))
        if not 1 <= len(knives) <= 64:
            raise ValueError(f"parameter knife_positions_counts = {knives}: expected 1..64 encoder counts, "
                             "one per knife")
        cfg["knife_count"] = len(knives)
        if p("kr") != 0.0:
            cfg["kr"] = p("kr")
        if p("lag_advance_s") >= 0.0:
            cfg["lag_advance_s"] = p("lag_advance_s")
        watchdog_clock = p("watchdog_clock")
        if watchdog_clock not in WATCHDOG_CLOCKS:
            raise ValueError(f"parameter watchdog_clock = {watchdog_clock!r}: expected one of "
                             f"{', '.join(map(repr, WATCHDOG_CLOCKS))}")
        controller = SpindleController(ControllerConfig(**cfg))   # ControllerConfigError is a ValueError
        kb_path, mass, rpm = p("knowledge_base_path"), p("cutterhead_mass_g"), p("rpm")
        knowledge = KnowledgeBase.load(kb_path) if kb_path else KnowledgeBase()
        if kb_path and not os.path.exists(kb_path):
            self.get_logger().info(f"no knowledge base at {kb_path} yet: it is written after the first "
                                   "identification (Identify)")
        entry = knowledge.lookup(mass, rpm)
        if entry is not None:
            controller.set_model(entry.model, entry.inter_sample, **entry.gains())
            controller.prepare_speed(rpm)   # the speed design (ms) must not land in sample 1
        self.kb_path, self.rpm_hint = kb_path, rpm
        self.job.mass_g = mass
        self.watchdog_clock = watchdog_clock
        self._period_s = cfg["control_period_s"]
        self._wall_watchdog = watchdog_clock != "none"   # 'plant': on until the plant says lockstep
        self.knowledge = knowledge
        self._applied, self._answered = AppliedReportMonitor(), (None, None)   # the driver's applied reports
        with self._live_lock:
            self._live_limits, self._live_change = {}, None
        self.controller = controller
        # the watchdog looks 5 times per stall window: every period without a horizon, every 60 with H = 300
        self._config_timers = [self.create_timer(self._period_s * max(1, controller.config.stall_periods // 5),
                                                 self._on_watchdog)]
        if watchdog_clock == "plant":
            self._config_timers.append(self.create_timer(PLANT_CLOCK_POLL_S, self._follow_plant_clock))
        if self._latest_reference is not None:
            self._on_reference(self._latest_reference)

    def _release_configuration(self):
        """Back to unconfigured: no controller, no configuration timers, no plant-clock clients."""
        for timer in self._config_timers:
            self.destroy_timer(timer)
        self._config_timers = []
        for client in self._mode_clients.values():
            self.destroy_client(client)
        self._mode_clients, self._mode_asked, self._plant_modes, self._plant_seen_s = {}, set(), {}, {}
        self._wall_watchdog = False
        self._pending_refs = []
        self.controller = None
        self.knowledge = None

    def _disarm(self, why: str):
        """Stop commanding: every further sample is answered with 0 V, reached through the slew limit from
        the last voltage; an identification running is ended.  The core is held in a fault, so that the
        next activation restarts its loop states, its stream checks and the index, as a re-arm does."""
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
        self._diag_fault_sent = False

    def _answer_zero(self, s: SpindleSample):
        """Not active: 0 V, from the last voltage through the slew limit; the horizon carries the rest
        of the ramp (then 0 V), so a driver applying it never steps."""
        step = self._param("slew_limit_v_per_s") / self._param("control_rate_hz")
        toward = lambda u: 0.0 if abs(u) <= step else u - math.copysign(step, u)  # noqa: E731
        u = self._idle_u = toward(self._idle_u)
        horizon, v = [], u
        for _ in range(self._param("horizon_samples")):
            v = toward(v)
            horizon.append(v)
        msg = ActuatorCommand(header=Header(stamp=s.header.stamp, frame_id=frames.ACTUATOR),
                              sample_index=s.sample_index, voltage_b_v=-u, voltage_d_v=u, saturated=False,
                              commander=self.name, horizon_voltage_d_v=horizon,
                              horizon_voltage_b_v=[-h for h in horizon], speed_rpm=s.spindle_speed_rpm)
        self.cmd_pub.publish(msg)
        self.commands += 1

    # --- samples ---
    def _on_sample(self, s: SpindleSample):
        self._handle([s] + self._take_waiting())

    def _handle(self, batch: list):
        """Samples in arrival order: the estimator takes each, only the newest is answered."""
        if not self._armed:
            self.caught_up += len(batch) - 1
            newest = batch[-1]
            self.driver_commander = newest.commander
            if self.controller is not None:
                self.job.install_fitted(self.controller)   # dropped by the core (not identifying): answered
            self._answer_zero(newest)
            self._last_stamp = newest.header.stamp
            self._last_sample_s = time.monotonic()
            return
        for older in batch[:-1]:
            self._process(older, answer=False)
            self.caught_up += 1
        self._process(batch[-1], answer=True)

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
        if self._live_change is not None:
            with self._live_lock:
                changes, self._live_change, self._live_limits = self._live_change, None, {}
            for change in changes:
                ctl.apply_live_change(change)
        self.job.before_sample(ctl, self._period_s)
        if not self._plant_modes and self.watchdog_clock == "plant":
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
                                s.spindle_speed_rpm, self._clock_s(), applied if self._applied.trusted else None,
                                sub_a, sub_b), answer)
        if answer:
            msg = ActuatorCommand(header=Header(stamp=s.header.stamp, frame_id=frames.ACTUATOR),
                                  sample_index=s.sample_index, voltage_b_v=cmd.voltage_b_v,
                                  voltage_d_v=cmd.voltage_d_v, saturated=cmd.saturated, commander=self.name,
                                  speed_rpm=cmd.speed_rpm)
            if cmd.horizon_u_v is not None:           # array.array: taken as is, not checked value by value
                u = cmd.horizon_u_v
                msg.horizon_voltage_d_v = array.array("d", u.tobytes())
                msg.horizon_voltage_b_v = array.array("d", np.negative(u).tobytes())
            self.cmd_pub.publish(msg)
            self.commands += 1
            self._answered = (s.sample_index, cmd.voltage_d_v)
        self._last_stamp = s.header.stamp
        self._last_sample_s = time.monotonic()
        self._report_fault_at_once()
        self.job.after_sample(ctl, s.spindle_speed_rpm, threaded=self._wall_watchdog)

    def _applied_reports_changed(self):
        """The driver's applied-voltage reports stopped (or started again) following the answered samples."""
        if self._applied.report:
            self.get_logger().error(self._applied.report)
        else:
            self.get_logger().info("the driver reports the applied voltages again: the estimator takes them")
        self.diagnostics.publish(advance=False)

    def _clock_s(self) -> float:
        return time.monotonic()

    def _on_watchdog(self):
        if self._armed and self._wall_watchdog and (waiting := self._take_waiting()):
            # samples that queued while this process did not run (the executor may call this timer first):
            # the stream is alive, so they are handled before the gap is judged
            self._handle(waiting)
        if self._armed and self._wall_watchdog and self.controller.watchdog(self._clock_s()):
            # fault: every answer carries 0 V until the core re-arms (or for good with rearm 0)
            self._report_fault_at_once()
            self.job.sweep_stopped(self.controller)

    def _follow_plant_clock(self):
        """watchdog_clock 'plant': ask each publisher of the samples for its 'mode' parameter. The
        wall-clock watchdog is off only while every one says 'lockstep' (the plant waits for this
        controller, so wall time between samples is no fault); a publisher without the parameter, one
        not answering yet, or none at all counts as real time."""
        pubs = {(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(contract.SPINDLE_SAMPLE)}
        now = time.monotonic()
        if pubs != set(self._plant_modes):
            for key in set(self._mode_clients) - pubs:
                self.destroy_client(self._mode_clients.pop(key))
                self._mode_asked.discard(key)
            self._plant_modes = {key: self._plant_modes.get(key) for key in pubs}
            self._plant_seen_s = {key: self._plant_seen_s.get(key, now) for key in pubs}
        for key, mode in self._plant_modes.items():
            if mode is not None:
                continue
            client = self._mode_clients.get(key)
            if client is None:
                client = self._mode_clients[key] = self.create_client(
                    GetParameters, f"{fully_qualified(*key)}/get_parameters")
            if key not in self._mode_asked and client.service_is_ready():
                self._mode_asked.add(key)
                future = client.call_async(GetParameters.Request(names=["mode"]))
                future.add_done_callback(lambda f, key=key: self._on_plant_mode(key, f))
        self._update_wall_watchdog(now)

    def _on_plant_mode(self, key, future):
        if key not in self._plant_modes or future.cancelled() or future.exception() is not None:
            return
        values = future.result().values
        mode = values[0].string_value if values and values[0].type == ParameterType.PARAMETER_STRING else ""
        self._plant_modes[key] = mode or "unknown"
        self._update_wall_watchdog(time.monotonic())

    def _update_wall_watchdog(self, now: float):
        """Off while every sample publisher says 'lockstep', or has not answered yet for less than
        PLANT_MODE_WAIT_S (a lock-step plant's first samples must not trip it); on otherwise."""
        waiting = lambda key: now - self._plant_seen_s[key] < PLANT_MODE_WAIT_S  # noqa: E731
        self._wall_watchdog = not (self._plant_modes and all(
            m == "lockstep" or (m is None and waiting(k)) for k, m in self._plant_modes.items()))

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time parameter changes (``ros2 param set``): only LIVE_PARAMETERS, validated by the core;
        applied at the next sample.  The descriptor ranges are checked by rclpy before this."""
        changes = {p.name: p.value for p in params}
        if self.controller is None:
            return SetParametersResult(successful=True)    # unconfigured: read (and checked) at configure
        fixed = sorted(n for n in changes if n not in LIVE_PARAMETERS)
        if fixed:
            return SetParametersResult(successful=False, reason=(
                f"lqg_controller: {', '.join(fixed)} read at start only (restart the node); "
                f"changeable while running: {', '.join(LIVE_PARAMETERS)}"))
        values = {k: float(v) for k, v in changes.items()}
        try:
            self.controller.check_live_change(**values)
        except ControllerConfigError as exc:
            return SetParametersResult(successful=False, reason=f"lqg_controller: refused, {exc}")
        limits = {k: v for k, v in values.items() if k != "learning_gain"}
        if limits:          # cheap: ready for the next sample
            with self._live_lock:
                self._live_limits.update(limits)
                self._queue_live(self.controller.prepare_live_change(**self._live_limits), replace_limits=True)
        if "learning_gain" in values:
            # the learning step's stability check takes ms to tens of ms: off the executor, so that no
            # sample waits for it; installed at the first sample after it is ready
            threading.Thread(target=self._prepare_learning_gain, args=(values["learning_gain"],),
                             name="live-learning-gain", daemon=True).start()
        return SetParametersResult(successful=True)

    def _prepare_learning_gain(self, gain: float):
        change = self.controller.prepare_live_change(learning_gain=gain)
        with self._live_lock:
            self._queue_live(change, replace_limits=False)

    def _queue_live(self, change, replace_limits: bool):
        """Under _live_lock: add a change for the next sample (a newer limits change replaces the older)."""
        queue = [c for c in (self._live_change or [])
                 if not (replace_limits and "learning_gain" not in c.changes)]
        self._live_change = queue + [change]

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

    def _reference_source_problem(self, msg: RunoutReference, since: float) -> str | None:
        """Why a reference's publisher is not accepted (None: accepted; '' : not on the graph yet, wait)."""
        name = msg.publisher
        if not name:
            return "names no publisher"
        short = name.rsplit("/", 1)[-1]
        if name not in self.allowed_reference_sources and short not in self.allowed_reference_sources:
            return f"from {name}, not an allowed publisher ({', '.join(self.allowed_reference_sources)})"
        if name not in publisher_names(self, contract.RUNOUT_REFERENCE):
            if time.monotonic() - since < REFERENCE_GRAPH_WAIT_S:
                return ""
            return f"from {name}, which does not publish on {contract.RUNOUT_REFERENCE} (name not on the graph)"
        return None

    def _on_reference(self, msg: RunoutReference, since: float | None = None):
        if since is None and (self._latest_reference is None or msg.revision >= self._latest_reference.revision):
            self._latest_reference = msg
        if self.controller is None:
            return                     # unconfigured: offered to the controller at configure
        since = time.monotonic() if since is None else since
        problem = self._reference_source_problem(msg, since)
        if problem == "":
            self._pending_refs.append((msg, since))    # discovery can lag the latched message: look again
            return
        if problem is not None:
            name = msg.publisher or "<unnamed>"
            self.refused_reference_sources[name] = self.refused_reference_sources.get(name, 0) + 1
            self._refuse(f"reference revision {msg.revision} refused: {problem} "
                         f"({self.refused_reference_sources[name]} from it so far)")
            return
        try:
            reference = reference_from_msg(msg)
        except ValueError as exc:
            self._refuse(f"reference revision {msg.revision}: {exc}")
            return
        try:
            self.controller.set_reference(reference)   # counts and records its own refusals
        except ValueError as exc:
            self.get_logger().warning(f"reference revision {msg.revision} refused: {exc}")

    def _refuse(self, reason: str):
        self.controller.refuse_reference(reason)
        self.get_logger().warning(reason)

    # --- the Identify action (a thin adapter over self.job) ---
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

    def _store_identification(self, entry):
        self.knowledge.store(entry)
        if self.kb_path:
            self.knowledge.save(self.kb_path)

    def on_stop(self, spin_once):
        """Before the executor stops (SIGINT/SIGTERM): a running identification is answered."""
        if self.job.busy:
            self.job.end("identification not finished: lqg_controller is shutting down")
            for _ in range(10):
                spin_once(0.02)

    def _gains(self) -> dict:
        c = self.controller.config
        return {"alpha": c.alpha, "beta": c.beta, "rho": c.rho, "gamma": c.gamma, "kr": c.kr}

    # --- status ---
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

    # --- diagnostics ---
    def _report_fault_at_once(self):
        """A fault is on /diagnostics at once, not at the next 1 Hz report (once per fault)."""
        if self.controller.mode is Mode.FAULT:
            if not self._diag_fault_sent:
                self._diag_fault_sent = True
                self.diagnostics.publish(advance=False)
        else:
            self._diag_fault_sent = False

    def _identification_state(self) -> str:
        state = self.job.state()
        if state == "none" and self.controller.mode is Mode.IDENTIFYING:
            return "fitting" if self.controller.identification_pending else "sweeping"
        return state

    def _judge(self, advance: bool = True):
        """The controller's status on /diagnostics; ``advance``: the 1 Hz report, which starts a new window."""
        now = time.monotonic()
        if not self._armed:     # not active (lifecycle): OK, nothing is commanded
            return diag.OK, f"{self._state_label()} (lifecycle): answering every sample with 0 V", {
                "lifecycle_state": self._state_label(), "last_voltage_v": self._idle_u, "commands": self.commands,
                "driver_commander": self.driver_commander or "none"}
        st = self.controller.status()
        handled = self.commands + self.caught_up
        t0, handled0, sat0, drop0 = self._diag_base
        if advance:
            self._diag_base = (now, handled, st.saturation_count, st.dropouts)
        window = diag.ControllerWindow(
            mode=str(st.mode), fault_reason=st.fault_reason, window_s=max(now - t0, 1e-6), samples=handled - handled0,
            since_sample_s=None if self._last_sample_s is None else now - self._last_sample_s,
            expected_rate_hz=1.0 / self._period_s, rate_checked=self._wall_watchdog,
            saturations=st.saturation_count - sat0, dropouts=st.dropouts - drop0, rivals=tuple(self.rivals))
        level, message = diag.controller_level(window)
        for problem in filter(None, (self._applied.report, self._samples_from.problem)):
            level, message = diag.ERROR, f"{problem}; " + message
        return level, message, {
            "mode": str(st.mode), "fault_reason": st.fault_reason or "none",
            "last_fault_reason": st.last_fault_reason or "none",
            "samples_processed": st.samples_processed, "samples_in_window": window.samples,
            "window_s": window.window_s, "sample_rate_hz": window.rate_hz,
            "expected_rate_hz": window.expected_rate_hz,
            "rate_checked": window.rate_checked,
            "since_last_sample_s": "never" if window.since_sample_s is None else window.since_sample_s,
            "saturation_count": st.saturation_count, "saturations_in_window": window.saturations,
            "dropouts": st.dropouts, "dropouts_in_window": window.dropouts,
            "watchdog_trips": st.watchdog_trips, "rearms": st.rearms,
            "identification": self._identification_state(),
            "identification_message": self.controller.identification_message or "none",
            "model_revision": st.model_revision, "gain_revision": st.gain_revision,
            "reference_revision": st.reference_revision, "rejected_references": st.rejected_references,
            "rms_tracking_error_um": st.rms_tracking_error_um, "index_seen": st.index_seen, "rpm": st.rpm,
            "commands": self.commands, "caught_up": self.caught_up,
            "rival_commanders": tuple(self.rivals), "driver_commander": self.driver_commander or "none",
            "applied_reports": "followed" if self._applied.trusted else "not followed: commanded voltages used",
        }

    def destroy_node(self):
        self.job.end("identification not finished: lqg_controller is shutting down")
        if self._identify_server is not None:
            self._identify_server.destroy()
            self._identify_server = None
        return super().destroy_node()


def main(argv=None) -> int:
    return run_node(LqgControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
