"""The command horizon on the simulated plant, in lock-step, with commands arriving late.

A real-time driver gets the fresh command for some periods and not for others, so it applies
predictions of varying age (``plant_sim.command_buffer``, the driver's rule). Here the plant and
the controller run in lock-step, and each command reaches the driver ``delay`` periods late, which
the test picks: the same arithmetic as in real time, without its timing noise.
"""
import random
from dataclasses import replace

import numpy as np
import pytest

from planer_bringup import evaluation, scenarios
from plant_sim.command_buffer import PREDICTED, CommandBuffer
from spindle_control.controller import SpindleController
from spindle_control.controller_io import Command

pytestmark = pytest.mark.scenario

RPM = 3000.0


class LateDriver:
    """The controller behind a driver that gets command n only at the tick ``n + delay(n)``; each
    sample reports what was applied, as ``spindle_plant`` does."""

    def __init__(self, controller, delay):
        self.controller, self.delay = controller, delay
        self.buffer = CommandBuffer()
        self.applied_u_v = None
        self._in_flight = []

    def __getattr__(self, name):
        return getattr(self.controller, name)

    def update(self, sample):
        cmd = self.controller.update(replace(sample, applied_u_v=self.applied_u_v))
        n = cmd.sample_index
        hz = cmd.horizon_u_v if cmd.horizon_u_v is not None else np.zeros(0)
        self._in_flight.append((n + self.delay(n), n, cmd, hz))
        waiting = []
        for due, k, c, h in self._in_flight:
            if due <= n:
                self.buffer.offer(k, c.voltage_b_v, c.voltage_d_v, -h, h)
            else:
                waiting.append((due, k, c, h))
        self._in_flight = waiting
        vb, vd, _, _ = self.buffer.voltages_for(n)
        self.applied_u_v = 0.5 * (vd - vb)
        return Command(n, vb, vd, cmd.saturated)


def _tracking(model, delay, seed=0):
    ref = scenarios.table_8_1_reference(RPM)
    base, grey = scenarios._split(model)
    ctl = LateDriver(SpindleController(scenarios.preset_controller_config("rig"), base, grey), delay)
    h = scenarios.Harness("rig", RPM, seed, ctl, ref.knife_position_counts,
                          tuple(60.0 + e * 1e-3 for e in ref.runout_um))
    h.run(5)
    ctl.set_reference(ref)
    rec = scenarios._settle_and_measure(h, 1.5, 60, "tracking, late commands")
    return evaluation.pulse_errors(rec, ref)["average_error_pct"], ctl.buffer


@pytest.fixture(scope="module")
def rig_model():
    return scenarios.identify_on_machine("rig", 0)


def test_predictions_of_varying_age_cost_almost_nothing(rig_model):
    fresh, buf = _tracking(rig_model, lambda n: 0)
    assert buf.counts[PREDICTED] == 0
    rng = random.Random(3)
    late, buf = _tracking(rig_model, lambda n: rng.choice((1, 2)))         # every period predicted, 1-2 old
    assert buf.counts[PREDICTED] > 0.99 * sum(buf.counts) and buf.watchdog_trips == 0
    rng = random.Random(4)
    mixed, buf = _tracking(rig_model, lambda n: rng.choice((0, 0, 1, 2, 5)))
    assert 0.3 < buf.counts[PREDICTED] / sum(buf.counts) < 0.8
    # a prediction that held the integrator and ignored the innovation cost 2.5x here (0.46 % vs 0.18 %)
    assert late < 1.25 * fresh and mixed < 1.25 * fresh, (fresh, late, mixed)
