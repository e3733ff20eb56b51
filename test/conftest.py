"""Launch-free ROS 2 test harness: in-process rclpy with a domain unique to the run, EventsExecutor spinning.

Fixtures
- ros_context: an initialised rclpy Context on this run's ROS_DOMAIN_ID; always shut down.
- spin_nodes(*nodes): spin nodes on an EventsExecutor in a background thread until the test ends.
- wait_for(predicate, timeout_s, what): poll until true, else fail naming what was awaited.
- ros_env: environment for subprocesses (same domain, loopback discovery).
Teardown checks that no thread started by the test survives (no leaked executors or participants).
"""
import os
import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor

# This test process's own domain (the project's conftest.py chose it: one per xdist worker and run).
DOMAIN_ID = int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture
def ros_env():
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    return env


@pytest.fixture
def ros_context():
    before = set(threading.enumerate())
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    try:
        yield context
    finally:
        context.try_shutdown()
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        leaked = [t for t in threading.enumerate() if t not in before and t.is_alive()]
        if not leaked:
            break
        time.sleep(0.01)
    assert not leaked, f"threads leaked by the test: {[t.name for t in leaked]}"


class _Spinner:
    def __init__(self, context, nodes):
        self.executor = EventsExecutor(context=context)
        self.nodes = list(nodes)
        for node in self.nodes:
            self.executor.add_node(node)
        self.stop_requested = threading.Event()
        self.thread = threading.Thread(target=self._run, name="test-spinner", daemon=True)
        self.error = None
        self.thread.start()

    def _run(self):
        # spin_once in a loop, not spin(): EventsExecutor.spin() in rclpy 7.1 deadlocks when shut down
        # from another thread (seen here), while a short spin_once returns to check the stop flag.
        try:
            while not self.stop_requested.is_set():
                self.executor.spin_once(timeout_sec=0.01)
        except Exception as exc:  # surfaced in stop(): a callback raised
            self.error = exc

    def stop(self):
        self.stop_requested.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        assert not self.thread.is_alive(), "executor thread did not stop"
        if self.error is not None:
            raise self.error


@pytest.fixture
def spin_nodes(ros_context):
    spinners = []

    def start(*nodes):
        spinner = _Spinner(ros_context, nodes)
        spinners.append(spinner)
        return spinner

    yield start
    for spinner in reversed(spinners):
        spinner.stop()


@pytest.fixture
def wait_for():
    def wait(predicate, timeout_s: float = 5.0, what: str = "condition"):
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
            time.sleep(0.002)
    return wait


class IdentifyCall:
    """One goal of lqg_controller's Identify action from ``node`` (spun elsewhere): ``done()``, ``result()``
    (Identify.Result), ``status`` (action_msgs GoalStatus), ``feedback`` (every Identify.Feedback), ``cancel()``."""

    def __init__(self, node, name=None, **goal):
        from rclpy.action import ActionClient
        from planer_msgs.action import Identify
        from planer_tools import contract
        self.feedback, self.status, self._result, self._handle = [], None, None, None
        self._done = threading.Event()
        self.client = ActionClient(node, Identify, name or contract.IDENTIFY_ACTION)
        self._goal = Identify.Goal(**goal)

    def ready(self) -> bool:
        return self.client.server_is_ready()

    def send(self):
        future = self.client.send_goal_async(self._goal, feedback_callback=lambda m: self.feedback.append(m.feedback))
        future.add_done_callback(self._accepted)
        return self

    def _accepted(self, future):
        self._handle = future.result()
        self._handle.get_result_async().add_done_callback(self._finished)

    def _finished(self, future):
        self.status, self._result = future.result().status, future.result().result
        self._done.set()

    def done(self) -> bool:
        return self._done.is_set()

    def result(self):
        return self._result

    def cancel(self):
        return self._handle.cancel_goal_async()


@pytest.fixture
def identify_call():
    """``identify_call(node, **goal)``: an IdentifyCall, not yet sent (``.send()``); ``node`` must be spinning."""
    return IdentifyCall
