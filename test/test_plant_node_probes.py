"""spindle_plant's probe oversampling and family parameters, on the node itself (no graph, no spinning):
the samples it publishes carry the sub-sample arrays; parameters it cannot honour are refused."""
import numpy as np
import pytest
from rclpy.parameter import Parameter

from plant_sim.family import draw_family_plant
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from plant_sim.driver_core import DriverParameterError
from plant_sim.spindle_plant_node import SpindlePlantNode

pytestmark = pytest.mark.graph

class _Published:
    def __init__(self):
        self.messages = []

    def publish(self, msg):
        self.messages.append(msg)


def _node(context, **params):
    return SpindlePlantNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def _samples(node, periods):
    """Publish sample 0, then close ``periods`` periods as the lock-step loop does (no command: 0 V)."""
    node.sample_pub = _Published()
    node.core.publish_sample()
    for _ in range(periods):
        node.core.close_period()
        node.core.publish_sample()
    return node.sample_pub.messages


@pytest.mark.parametrize("oversampling", [10, 5, 2])
def test_samples_carry_the_probe_readings_within_the_period(ros_context, oversampling):
    node = _node(ros_context, surface_revs=0, seed=4, probe_oversampling=oversampling)
    try:
        msgs = _samples(node, 30)
    finally:
        node.destroy_node()
    assert len(msgs[0].eddy_a_sub_um) == 0 and len(msgs[0].eddy_b_sub_um) == 0   # sample 0 closes no period
    for m in msgs[1:]:
        assert len(m.eddy_a_sub_um) == len(m.eddy_b_sub_um) == oversampling
        assert (m.eddy_a_sub_um[-1], m.eddy_b_sub_um[-1]) == (m.eddy_a_um, m.eddy_b_um)
    # the same machine stepped directly: every (10 / N)-th sub-step's reading, oldest first
    machine = SimulatedSpindle(SpindleConfig(), seed=4)
    probes = np.zeros((10, 2))
    every = 10 // oversampling
    for m in msgs[1:]:
        machine.step(0.0, 0.0, probes=probes)
        assert list(m.eddy_a_sub_um) == list(probes[every - 1::every, 0])
        assert list(m.eddy_b_sub_um) == list(probes[every - 1::every, 1])


def test_oversampling_1_publishes_empty_arrays_and_the_same_readings(ros_context):
    plain, over = _node(ros_context, surface_revs=0, probe_oversampling=1), None
    try:
        a = _samples(plain, 20)
    finally:
        plain.destroy_node()
    over = _node(ros_context, surface_revs=0)
    try:
        b = _samples(over, 20)
    finally:
        over.destroy_node()
    assert all(len(m.eddy_a_sub_um) == 0 == len(m.eddy_b_sub_um) for m in a)
    assert [(m.eddy_a_um, m.eddy_b_um) for m in a] == [(m.eddy_a_um, m.eddy_b_um) for m in b]


def test_family_preset_draws_the_plant_of_plant_seed(ros_context):
    node = _node(ros_context, preset="family", plant_seed=17, surface_revs=0)
    try:
        assert node.machine.family_plant == draw_family_plant(17)
        msgs = _samples(node, 5)
        assert all(len(m.eddy_a_sub_um) == 10 for m in msgs[1:])
        desc = node.describe_parameter("plant_seed")
        assert desc.read_only and "family" in desc.description
        assert "'family'" in node.describe_parameter("preset").description
        assert node.describe_parameter("probe_oversampling").read_only
    finally:
        node.destroy_node()


def test_the_default_reads_the_probes_at_every_integration_sub_step(ros_context):
    for params, rows in ((dict(), 10), (dict(preset="family"), 10), (dict(preset="appendix-b"), 1),
                         (dict(control_rate_hz=10000.0), 1), (dict(control_rate_hz=2000.0), 5)):
        node = _node(ros_context, surface_revs=0, **params)
        try:
            assert node.hardware.probe_oversampling == rows, params
        finally:
            node.destroy_node()


@pytest.mark.parametrize("params, expected", [
    (dict(probe_oversampling=3), "probe_oversampling = 3: expected 0 (all sub-steps) or one of [1, 2, 5, 10]"),
    (dict(probe_oversampling=-1), "probe_oversampling = -1: expected 0 (all sub-steps) or one of [1, 2, 5, 10]"),
    (dict(preset="family", probe_oversampling=20), "probe_oversampling = 20: expected 0 (all sub-steps) or one of"),
    (dict(preset="appendix-b", probe_oversampling=10), "or one of [1] (preset 'appendix-b'"),
    (dict(control_rate_hz=10000.0, probe_oversampling=10), "or one of [1] (at this control rate"),
    (dict(control_rate_hz=2000.0, probe_oversampling=2), "probe_oversampling = 2: expected 0 (all sub-steps) or "
                                                         "one of [1, 5]"),
    (dict(preset="family", plant_seed=-1), "SpindleConfig.plant_seed = -1: expected an integer >= 0"),
])
def test_parameters_the_plant_cannot_honour_are_refused(ros_context, params, expected):
    with pytest.raises(DriverParameterError) as err:
        _node(ros_context, surface_revs=0, **params)
    assert expected in str(err.value) and "\n" not in str(err.value)
