"""zero_controller: the trivial controller, answering every SpindleSample at once with 0 V.

Closes the lock-step loop for open-loop runs (uncontrolled vibration, passive cutting) and is the
peer of the lock-step round-trip benchmark.

Diagnostics: "zero_controller: answers" on /diagnostics at 1 Hz (hardware_id "none: 0 V"): samples received
and answered per second over the window; WARN when fewer are answered than arrive.
"""
import sys
import time

from rclpy.node import Node
from std_msgs.msg import Header

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools import frames
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.graph import first_source_subscription
from planer_tools.node_main import run_node


class ZeroControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("zero_controller", **kwargs)
        self.answered = self.received = 0
        self._window = (time.monotonic(), 0, 0)     # start of the report window: received, answered then
        self._name = self.get_fully_qualified_name()
        self.pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self._source = first_source_subscription(self, SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample,
                                                 contract.CONTROL_STREAM)[1]        # one driver
        self.diagnostics = DiagnosticReporter(self, "answers", "none: 0 V", self._judge)

    def _judge(self, advance: bool):
        now = time.monotonic()
        t0, r0, a0 = self._window
        window_s = max(now - t0, 1e-9)
        received, answered = self.received - r0, self.answered - a0
        if advance:
            self._window = (now, self.received, self.answered)
        problem = diag.throughput_problem(answered, received, "samples answered")
        level = diag.ERROR if self._source.problem else (diag.WARN if problem else diag.OK)
        return level, "; ".join(filter(None, (self._source.problem, problem))) or "answering with 0 V", {
            "sample_rate_hz": received / window_s, "answer_rate_hz": answered / window_s,
            "answered": self.answered}

    def _on_sample(self, sample: SpindleSample):
        self.received += 1
        self.pub.publish(ActuatorCommand(header=Header(stamp=sample.header.stamp, frame_id=frames.ACTUATOR),
                                         sample_index=sample.sample_index, commander=self._name))
        self.answered += 1


def main(argv=None) -> int:
    return run_node(ZeroControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
