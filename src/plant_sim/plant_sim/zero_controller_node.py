"""zero_controller: the trivial controller, answering every SpindleSample at once with 0 V.

Closes the lock-step loop for open-loop runs (uncontrolled vibration, passive cutting) and is the
peer of the lock-step round-trip benchmark.
"""
import sys

from rclpy.node import Node

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from planer_tools.node_main import run_node


class ZeroControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("zero_controller", **kwargs)
        self.answered = 0
        self._name = self.get_fully_qualified_name()
        self.pub = self.create_publisher(ActuatorCommand, contract.ACTUATOR_COMMAND, contract.CONTROL_STREAM)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM)

    def _on_sample(self, sample: SpindleSample):
        self.pub.publish(ActuatorCommand(sample_index=sample.sample_index, stamp=sample.stamp,
                                         commander=self._name))
        self.answered += 1


def main(argv=None) -> int:
    return run_node(ZeroControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
