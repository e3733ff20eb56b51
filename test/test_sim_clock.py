"""One timeline: spindle_plant publishes its plant time on /clock (the samples' stamps, from 0), nodes with
use_sim_time true follow it, and their /diagnostics (and the plant's own) are stamped in plant time."""
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from planer_msgs.msg import SpindleSample
from planer_tools import contract
from plant_sim.driver_core import DriverParameterError
from plant_sim.spindle_plant_node import SpindlePlantNode
from plant_sim.zero_controller_node import ZeroControllerNode

pytestmark = pytest.mark.graph

WALL_EPOCH_S = 1.0e9     # wall-clock stamps are beyond this (2001 on); plant time is seconds since 0
EVERY = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE)


def _s(t) -> float:
    return t.sec + 1e-9 * t.nanosec


class Listener(Node):
    """/clock, the samples and /diagnostics; its own clock is the wall clock (use_sim_time false)."""

    def __init__(self, context):
        super().__init__("clock_listener", context=context)
        self.clocks, self.stamps, self.statuses = [], {}, []
        self.create_subscription(Clock, contract.CLOCK, lambda m: self.clocks.append(_s(m.clock)), EVERY)
        self.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE,
                                 lambda m: self.stamps.__setitem__(m.sample_index, _s(m.header.stamp)), EVERY)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS,
                                 lambda m: self.statuses.extend((s.name, _s(m.header.stamp)) for s in m.status), 100)

    def stamped(self, name):
        return [t for n, t in self.statuses if n == name]


def _plant(ctx, **kw):
    params = {"surface_revs": 0, **kw}
    return SpindlePlantNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_lockstep_clock_is_the_sample_time_and_sim_time_nodes_stamp_with_it(ros_context, spin_nodes, wait_for):
    samples = 3000
    listen = Listener(ros_context)
    spin_nodes(listen)
    plant = _plant(ros_context, max_samples=samples)
    zero = ZeroControllerNode(context=ros_context, parameter_overrides=[Parameter("use_sim_time", value=True)])
    wait_for(lambda: plant.clock_pub.get_subscription_count() >= 2, timeout_s=30,
             what="/clock subscribers (the listener and the use_sim_time node)")
    spin_nodes(plant, zero)
    wait_for(lambda: plant.finished and len(listen.stamps) == samples and listen.clocks
             and listen.clocks[-1] == listen.stamps[samples - 1], timeout_s=120, what="the run's last /clock")

    # plant time: sample k at k ms from 0; /clock is the sample time, in order
    assert listen.stamps[0] == 0.0 and listen.stamps[samples - 1] == pytest.approx((samples - 1) * 1e-3, abs=1e-9)
    times = set(listen.stamps.values())
    assert all(c in times for c in listen.clocks)
    assert all(b > a for a, b in zip(listen.clocks, listen.clocks[1:]))
    assert len(listen.clocks) > samples // 2       # every sample's (keep-last 1: a busy reader may skip some)

    # the use_sim_time node follows /clock; its reports carry plant time, the listener's clock is wall time
    wait_for(lambda: listen.stamped("zero_controller: answers"), timeout_s=60, what="a sim-time diagnostics report")
    wait_for(lambda: zero.get_clock().now().nanoseconds == round(listen.clocks[-1] * 1e9), timeout_s=30,
             what="the use_sim_time node's clock at the last /clock")
    assert all(0.0 < t <= listen.clocks[-1] for t in listen.stamped("zero_controller: answers"))
    assert listen.get_clock().now().nanoseconds * 1e-9 > WALL_EPOCH_S
    wait_for(lambda: listen.stamped("spindle_plant: driver"), timeout_s=30, what="the plant's report")
    assert all(0.0 <= t <= listen.clocks[-1] for t in listen.stamped("spindle_plant: driver"))


def test_realtime_clock_every_n_samples(ros_context, spin_nodes, wait_for):
    samples, every = 600, 10
    listen = Listener(ros_context)
    spin_nodes(listen)
    plant = _plant(ros_context, mode="realtime", max_samples=samples, clock_every_samples=every)
    wait_for(lambda: plant.clock_pub.get_subscription_count() >= 1 and plant.sample_pub.get_subscription_count() >= 1,
             timeout_s=30, what="discovery")
    spin_nodes(plant)
    last = (samples - 1) // every * every
    wait_for(lambda: last in listen.stamps and listen.clocks and listen.clocks[-1] == listen.stamps[last],
             timeout_s=120, what="the last /clock of the run")
    by_time = {t: k for k, t in listen.stamps.items()}
    assert listen.clocks and all(by_time[c] % every == 0 for c in listen.clocks)
    assert listen.clocks[-1] == pytest.approx(last * 1e-3, abs=1e-9)


def test_plant_cannot_follow_the_clock_it_publishes(ros_context):
    with pytest.raises(DriverParameterError, match="use_sim_time"):
        _plant(ros_context, use_sim_time=True)
    plant = _plant(ros_context, publish_clock=False)
    try:
        assert plant.clock_pub is None and plant.count_publishers(contract.CLOCK) == 0
    finally:
        plant.destroy_node()
