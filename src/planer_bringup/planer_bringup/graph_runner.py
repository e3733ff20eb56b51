"""Running a ROS graph of the machine's nodes: in this process (one executor) or one process per node.

``NodeSpec`` names a node (package, executable, ``module:Class`` factory, parameter files and the run's
own parameters); ``_Graph`` starts the nodes (in-process, or as ``ros2 run`` would: ``lib/<package>/<executable>
--ros-args --params-file ... -p ...`` from the install prefix; in-process nodes get the same arguments), brings
the managed ones up through their lifecycle services, adds an observer node that only listens (``_Observer``:
the topics the scenarios' JSON is computed from) and spins until a condition holds.  The scenarios are in
``machine_graph``; the real-time runs in ``realtime``.

``light=True`` (real-time runs, where this observer is one more process on the cores): the samples are
received best-effort and only counted (``samples``, ``last_index``), none kept.  ``log_dir``: each child's
stderr goes to ``<log_dir>/<executable>.log`` instead of a pipe (a long run's log would fill a pipe and
block the node).
"""
from __future__ import annotations

import importlib
import math
import os
import signal
import subprocess
import time
from collections import deque
from dataclasses import dataclass, field

__all__ = ["GraphError", "NodeSpec", "find_executable"]

ANSWER_WAIT_S = 10.0             # a service answer not here by then is taken for lost (see transition)
CHECK_EVERY_S = 0.02              # how often spin_until evaluates its condition [s, wall]
FEED_LOG_LEN = 200_000            # FeedSamples the observer keeps (table position by sample index)


class GraphError(RuntimeError):
    """The graph did not produce what the scenario waits for (names the phase and what is missing)."""


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    factory: str                  # "module:Class" for the in-process graph
    parameters: dict = field(default_factory=dict)   # the run's own settings, over the files
    params_files: tuple = ()      # --params-file paths (machine_config), in order
    managed: bool = False         # a lifecycle node: started with autostart:=false, brought up by the graph
    rt_priority: int = 0          # as a process: SCHED_RR at this priority (``chrt -r``; 0 = the default policy)
    namespace: str = "/"          # the node's namespace (``-r __ns:=``): one head of several under /top, /bottom

    def ros_args(self) -> list:
        """``--ros-args --params-file F ... -p k:=v ...``.  rcl applies the files over the ``-p`` assignments
        whatever their order, so a run setting that a file also sets is refused (GraphError)."""
        if self.params_files and self.parameters:
            from .machine_config import node_parameters
            for path in self.params_files:
                if clash := sorted(set(self.parameters) & set(node_parameters([path], self.executable))):
                    raise GraphError(f"{self.executable}: {', '.join(clash)} set both by {path} and on the command "
                                     "line (the file would win): set it in one place")
        args = ["--ros-args"] + (["-r", f"__ns:={self.namespace}"] if self.namespace != "/" else [])
        for path in self.params_files:
            args += ["--params-file", path]
        for k, v in ({**self.parameters, "autostart": False} if self.managed else self.parameters).items():
            args += ["-p", f"{k}:={_yaml(v)}"]
        return args

    def command(self) -> list:
        """argv as ``ros2 run package executable --ros-args --params-file F -p k:=v ...`` would start it;
        with ``rt_priority`` P as ``chrt -r P ros2 run ...`` would (the process and the threads it starts,
        DDS's among them, under SCHED_RR: a real-time loop that a busy machine's other processes do not
        delay; round-robin, not FIFO, so that the process's own threads of one priority share the CPU:
        under SCHED_FIFO a start could leave the plant publishing nothing, README "Quality in real time")."""
        argv = [find_executable(self.package, self.executable), *self.ros_args()]
        if self.rt_priority:
            return [*rt_prefix(self.rt_priority), *argv]
        return argv


def rt_prefix(priority: int) -> list:
    """``chrt -r priority``, checked: GraphError naming what is missing when this machine refuses it."""
    import shutil
    if not (isinstance(priority, int) and 1 <= priority <= 99):
        raise GraphError(f"rt_priority = {priority!r}: expected 1..99 (SCHED_RR)")
    chrt = shutil.which("chrt")
    if chrt is None:
        raise GraphError("rt_priority: no chrt (util-linux) on PATH")
    probe = subprocess.run([chrt, "-r", str(priority), "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        raise GraphError(f"rt_priority {priority}: this user may not use SCHED_RR ({probe.stderr.strip()}); "
                         "expected root, CAP_SYS_NICE or an rtprio limit (ulimit -r) of at least the priority")
    return [chrt, "-r", str(priority)]


def usable_rt_priority(priority: int) -> int:
    """``priority`` where this user may start a process under SCHED_RR at it (``rt_prefix``), else 0."""
    try:
        rt_prefix(priority)
        return priority
    except GraphError:
        return 0


def _yaml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, str):
        return "'" + v + "'"
    return str(v)


def find_executable(package: str, executable: str) -> str:
    """``<prefix>/lib/<package>/<executable>`` on AMENT_PREFIX_PATH (what ``ros2 run`` looks up)."""
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        path = os.path.join(prefix, "lib", package, executable)
        if prefix and os.access(path, os.X_OK):
            return path
    raise GraphError(f"executable {package}/{executable} not found under AMENT_PREFIX_PATH "
                     "(source install/setup.bash or env.sh first)")


# ----------------------------------------------------------------------------------- the observer
class _Observer:
    """Listens to the graph on a plain rclpy node (``_Graph.obs_node``) and keeps what the JSON needs."""

    def __init__(self, node, light: bool = False):
        from diagnostic_msgs.msg import DiagnosticArray
        from planer_msgs.msg import (ControllerStatus, DefectDiagnosis, FeedSample, RunoutReference, SpindleSample,
                                     SurfaceProfile, SurfaceQuality)
        from planer_tools import contract
        from planer_tools.graph import first_source_subscription
        self.gt_quality, self.measured, self.gt_profiles, self.measured_profiles = [], [], [], []
        self.references, self.diagnoses, self.corrector = [], [], {}
        self.pipeline_status = None       # (level, message) of dps_pipeline's latest report
        self.feed = None
        self.status = None
        self.samples = 0
        self.last_index = -1              # sample_index of the newest sample received
        self.applied_source = -1          # its applied_source (SpindleSample.APPLIED_*): what the driver used
        self.plant = {}                   # the plant's latest /diagnostics KeyValues ("spindle_plant: driver")
        self.plant_reports = 0            # how many of those reports arrived
        # (sample_index, revolution, angle, eddy a, eddy b, index seen) of the latest turns
        self.last_samples = deque(maxlen=6000)
        self.feed_log = deque(maxlen=FEED_LOG_LEN)    # (sample_index, table position mm) of every FeedSample
        self._SurfaceProfile = SurfaceProfile
        sub = node.create_subscription
        sub(SurfaceQuality, contract.GROUND_TRUTH_QUALITY, self.gt_quality.append, contract.RESULTS)
        sub(SurfaceQuality, contract.SURFACE_QUALITY, self._on_quality, contract.RESULTS)
        sub(SurfaceProfile, contract.GROUND_TRUTH_PROFILE, self.gt_profiles.append, contract.GROUND_TRUTH_STREAM)
        sub(SurfaceProfile, contract.MEASURED_PROFILE, self._on_measured_profile, contract.RESULTS)
        first = lambda t, topic, cb, qos: first_source_subscription(node, t, topic, cb, qos)[0]  # noqa: E731
        first(FeedSample, contract.FEED_SAMPLE, self._on_feed, contract.CONTROL_STREAM)
        self._node = node
        if light:
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            self._sample_sub = first(SpindleSample, contract.SPINDLE_SAMPLE, self._count_sample,
                                     QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        else:
            self._sample_sub = first(SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM)
        sub(ControllerStatus, contract.CONTROLLER_STATUS, self._on_status, contract.RESULTS)
        sub(RunoutReference, contract.RUNOUT_REFERENCE, self.references.append, contract.LATCHED)
        sub(DefectDiagnosis, contract.DEFECT_DIAGNOSIS, self.diagnoses.append, contract.RESULTS)
        sub(DiagnosticArray, contract.DIAGNOSTICS, self._on_diagnostics, 10)

    def stop_samples(self):
        """Stop taking the 1 kHz samples (``samples``, ``last_index``, ``applied_source`` stay as they were):
        a long real-time run whose figures come from the nodes' own counters keeps this process off the cores."""
        if self._sample_sub is not None:
            self._node.destroy_subscription(self._sample_sub)
            self._sample_sub = None

    def _on_quality(self, msg):
        if msg.source == self._SurfaceProfile.SOURCE_MEASURED and not msg.heights_normalised:
            self.measured.append(msg)

    def _on_measured_profile(self, msg):
        if not msg.normalised:
            self.measured_profiles.append(msg)

    def _on_feed(self, msg):
        self.feed = msg
        self.feed_log.append((int(msg.sample_index), float(msg.position_mm)))

    def _on_status(self, msg):
        self.status = msg

    def _count_sample(self, msg):
        self.samples += 1
        self.last_index = msg.sample_index
        self.applied_source = msg.applied_source

    def _on_sample(self, msg):
        self.samples += 1
        self.last_index = msg.sample_index
        self.applied_source = msg.applied_source
        self.last_samples.append((msg.sample_index, msg.revolution, msg.angle_rad, msg.eddy_a_um, msg.eddy_b_um,
                                  msg.index_seen))

    def _on_diagnostics(self, msg):
        for st in msg.status:
            if st.name == "runout_corrector: correction":
                self.corrector = {kv.key: kv.value for kv in st.values}
                self.corrector["message"] = st.message
            elif st.name == "dps_pipeline: pipeline":
                self.pipeline_status = (int.from_bytes(st.level, "little") if isinstance(st.level, bytes)
                                        else int(st.level), st.message)
            elif st.name == "spindle_plant: driver":
                self.plant = {kv.key: kv.value for kv in st.values}
                self.plant_reports += 1

    @property
    def table_mm(self) -> float:
        return float(self.feed.position_mm) if self.feed is not None else math.nan


# ----------------------------------------------------------------------------------- running a graph
class _Graph:
    """The nodes (in this process or as child processes) plus the observer, and a spin loop."""

    def __init__(self, specs, processes: bool, progress: bool, light: bool = False, log_dir: str | None = None,
                 namespace: str = "/"):
        import rclpy
        from rclpy.experimental import EventsExecutor
        self.rclpy, self.processes, self.progress = rclpy, processes, progress
        self.context = rclpy.Context()
        domain = int(os.environ.get("ROS_DOMAIN_ID", 20 + os.getpid() % 80))
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")   # DDS on loopback unless asked
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        rclpy.init(context=self.context, domain_id=domain)
        self.executor = EventsExecutor(context=self.context)
        self.nodes, self.children = [], []
        self.specs = []
        self.by_exe = {}
        self.log_dir = log_dir
        self._up = False
        for spec in specs:
            self.add(spec)
        self.obs_node = rclpy.create_node("machine_observer", context=self.context, namespace=namespace)
        self.observer = _Observer(self.obs_node, light)
        self.executor.add_node(self.obs_node)
        self._clients = {}
        self.started = time.monotonic()
        try:
            self.bring_up()
            self._up = True             # a managed node added from now on is brought up as it is added
        except BaseException:
            self.close()
            raise

    def add(self, spec: NodeSpec):
        """Start one more node (a child process or a node on this executor)."""
        if self.processes:
            err = subprocess.PIPE
            if self.log_dir is not None:
                err = open(os.path.join(self.log_dir, f"{spec.executable}.log"), "w")
            self.children.append(subprocess.Popen(spec.command(), env=self.env, stdout=subprocess.DEVNULL,
                                                  stderr=err, text=True, start_new_session=True))
            if err is not subprocess.PIPE:
                err.close()            # the child has its own descriptor
        else:
            module, cls = spec.factory.split(":")
            node_cls = getattr(importlib.import_module(module), cls)
            node = node_cls(context=self.context, cli_args=spec.ros_args())   # as the process would parse them
            self.nodes.append(node)
            self.by_exe[spec.executable] = node
            self.executor.add_node(node)
        self.specs.append(spec)
        if self._up and spec.managed:
            for verb in ("configure", "activate"):
                self.transition(spec.executable, verb)

    def child(self, executable: str) -> subprocess.Popen:
        """The child process running ``executable`` (processes=True)."""
        for spec, child in zip(self.specs, self.children):
            if spec.executable == executable:
                return child
        raise GraphError(f"no child process runs {executable}")

    def stop(self, executable: str, timeout_s: float = 30.0) -> int:
        """SIGINT to one child and wait for it (a node that writes a file on shutdown, then the rest)."""
        child = self.child(executable)
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
            try:
                child.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        return child.returncode

    def stderr_tail(self, executable: str) -> str:
        """The last line the child wrote on stderr ('' if none or not kept)."""
        child = self.child(executable)
        if self.log_dir is not None:
            try:
                with open(os.path.join(self.log_dir, f"{executable}.log")) as f:
                    lines = f.read().strip().splitlines()
            except OSError:
                return ""
        else:
            lines = (child.stderr.read() or "").strip().splitlines() if child.stderr else []
        return lines[-1] if lines else ""

    def say(self, text: str):
        from planer_tools.progress import say
        say(text, self.progress)

    def spin_until(self, done, what: str, timeout_s: float = 600.0, quiet: bool = False):
        """Spin until ``done()``; one progress line (``quiet``: none, for the short waits of a bring-up)."""
        from planer_tools.progress import phase
        start = last = time.monotonic()
        checked = -1.0
        with phase(what.strip(), None, self.progress and not quiet, "samples") as bar:
            while True:
                now = time.monotonic()
                if now - checked >= CHECK_EVERY_S:   # the conditions scan the recorded topics: not after every event
                    if done():
                        bar.set(self.observer.samples)
                        return
                    checked = now
                    self._check_children(what)
                if now - start > timeout_s:
                    raise GraphError(f"{what}: nothing after {timeout_s:.0f} s (table at "
                                     f"{self.observer.table_mm:.1f} mm, {self.observer.samples} samples seen)")
                self.executor.spin_once(timeout_sec=0.05)
                if time.monotonic() - last > 0.5:
                    last = time.monotonic()
                    st = self.observer.status
                    bar.set(self.observer.samples)
                    bar.postfix(f"{self.observer.samples / 1000.0:.1f} s simulated, table "
                                f"{self.observer.table_mm:.0f} mm"
                                + (f", reference rev {st.reference_revision}" if st else ""))

    def _check_children(self, what: str):
        for spec, child in zip(self.specs, self.children):
            if child.poll() is not None:
                err = self.stderr_tail(spec.executable)
                raise GraphError(f"{what}: node {spec.executable} exited with {child.returncode}"
                                 + (f": {err}" if err else ""))

    def bring_up(self):
        """Configure, then activate, every managed node (started with ``autostart:=false``) through its
        lifecycle services (relative: in the observer's namespace) as ``planer-lifecycle`` would, from the
        list's end: the node list starts at the driver, so the consumers (camera, controller) are up before
        the driver's clock starts."""
        for spec in reversed(self.specs):
            if spec.managed:
                for verb in ("configure", "activate"):
                    self.transition(spec.executable, verb)

    def transition(self, executable: str, verb: str, timeout_s: float = 120.0):
        """One lifecycle transition (``configure``, ``activate``, ``deactivate``, ``cleanup``) of a managed
        node, through ``<node>/change_state``; GraphError when refused.

        DDS may drop the answer to a request sent the moment a service is discovered (the reply writer not
        yet matched), so an unanswered request is followed by ``get_state``: the transition is sent again
        only if the node is still in the state it started from."""
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        ids = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP}
        goal = {"configure": State.PRIMARY_STATE_INACTIVE, "activate": State.PRIMARY_STATE_ACTIVE,
                "deactivate": State.PRIMARY_STATE_INACTIVE, "cleanup": State.PRIMARY_STATE_UNCONFIGURED}[verb]
        change = self._client(ChangeState, f"{executable}/change_state")
        get = self._client(GetState, f"{executable}/get_state")
        self.spin_until(lambda: change.service_is_ready() and get.service_is_ready(),
                        f"waiting for {executable}'s lifecycle services", 60, quiet=True)
        deadline = time.monotonic() + timeout_s
        while True:
            future = change.call_async(ChangeState.Request(transition=Transition(id=ids[verb])))
            if self._answered(future, ANSWER_WAIT_S):
                if future.result().success:
                    return
                err = self.stderr_tail(executable) if self.processes else ""
                raise GraphError(f"{executable} refused lifecycle transition {verb}" + (f": {err}" if err else ""))
            state = get.call_async(GetState.Request())
            if self._answered(state, ANSWER_WAIT_S) and state.result().current_state.id == goal:
                return                               # done; only its answer was lost
            if time.monotonic() > deadline:
                raise GraphError(f"{executable}: {verb}: no answer from its lifecycle services in {timeout_s:.0f} s")

    def _client(self, srv_type, service: str):
        if service not in self._clients:
            self._clients[service] = self.obs_node.create_client(srv_type, service)
        return self._clients[service]

    def _answered(self, future, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not future.done() and time.monotonic() < end:
            self._check_children("lifecycle bring-up")
            self.executor.spin_once(timeout_sec=0.05)
        return future.done()

    def identify(self):
        """The controller's Identify action, as ``planer-identify`` sends it; GraphError unless it succeeds."""
        res = self.identify_result(self.send_identify())
        if not res.success:
            raise GraphError(f"identification failed: {res.message}")
        return {"message": res.message, "fit_pct": float(res.fit_pct), "order": int(res.model_order)}

    def send_identify(self, **goal):
        """Send the Identify goal (its fields, e.g. ``sweep_duration_s``), accepted; ``identify_result`` waits."""
        from rclpy.action import ActionClient
        from planer_msgs.action import Identify
        from planer_tools import contract
        client = self._clients.get("identify") or ActionClient(self.obs_node, Identify, contract.IDENTIFY_ACTION)
        self._clients["identify"] = client
        self.spin_until(client.server_is_ready, "waiting for the controller's Identify action", 120)
        self.say("  Identify: sine sweep, N4SID + PEM, LQG design")
        goal = client.send_goal_async(Identify.Goal(**goal))
        self.spin_until(goal.done, "sending the Identify goal", 60, quiet=True)
        if not goal.result().accepted:
            raise GraphError("the controller did not accept the Identify goal")
        return goal.result().get_result_async()

    def identify_result(self, future):
        self.spin_until(future.done, "identifying", 600)
        return future.result().result

    def set_parameters(self, executable: str, **values):
        """As ``ros2 param set``: through the node's parameter service."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.obs_node.create_client(SetParameters, f"{executable}/set_parameters")
        self.spin_until(client.service_is_ready, f"waiting for {executable}'s parameter service", 60)
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        future = client.call_async(req)
        self.spin_until(future.done, f"setting {executable} parameters", 60)
        bad = [r.reason for r in future.result().results if not r.successful]
        if bad:
            raise GraphError(f"{executable} refused parameters {values}: {bad[0]}")

    def close(self):
        for child in self.children:
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
        for child in self.children:
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
            if child.stderr:
                child.stderr.close()
        for node in self.nodes + [self.obs_node]:
            node.destroy_node()
        self.executor.shutdown()
        self.context.try_shutdown()
