"""The controller on family plants it was not built for: what it identifies between the samples, and
the tracking figure against the bar (issue figures over seeds 1-20: ``planer-machine --plant-seeds``)."""
import math

import numpy as np
import pytest

from planer_bringup import family_runs, scenarios
from planer_bringup.lockstep import LockStep
from plant_sim.simulator_interface import SimulatorInterface
from spindle_control.controller_io import Command
from plant_sim.family import draw_family_plant, hold_floor_reduction_pct
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from spindle_control.reference import CUTTERHEAD_RATIO

pytestmark = pytest.mark.scenario

# a slow plant (1.3 ms dead time, 0.4 ms lag) and one with its second mode at 1.08 kHz, the latter also
# with the driver's linear set-point hold (identified through the in-process driver core, checked against
# the machine stepped directly: the hold is the machine's either way)
PLANTS = ((2, "zoh"), (11, "zoh"), (11, "linear"))


@pytest.fixture(scope="module")
def identified():
    return {(ps, hold): scenarios.identify_on_machine("family", 0, plant_seed=ps, hold=hold) for ps, hold in PLANTS}


def _harmonics(angle, count=4):
    cols = [np.ones_like(angle)]
    for h in range(1, count + 1):
        cols += [np.cos(h * angle), np.sin(h * angle)]
    return np.column_stack(cols)


@pytest.mark.parametrize("plant_seed, hold", PLANTS)
def test_the_response_between_the_samples_matches_the_plants_truth(identified, plant_seed, hold):
    draw = draw_family_plant(plant_seed)
    assert draw.first_mode_hz != 500.0 and draw.dead_time_s != 1e-3      # not the rig's constants
    model = identified[(plant_seed, hold)].inter_sample
    assert model is not None and model.phases == 10
    # the identified dead time: the drawn one plus the rise through the lag and the modes
    assert draw.dead_time_s <= model.delay_s(0.05) <= draw.dead_time_s + 1e-3
    machine = SimulatedSpindle(SpindleConfig(preset="family", plant_seed=plant_seed, rpm=1500.0, hold=hold), seed=5)
    rng = np.random.default_rng(1)
    u = np.repeat(rng.uniform(-40.0, 40.0, 300), 4)              # held random steps, 4 ms each
    rows = machine.truth_substeps
    truth, out, angle = np.zeros((rows, 2)), np.empty((u.size, rows)), np.empty((u.size, rows))
    start = machine.last_reading.true_angle_rad
    for k, v in enumerate(u):
        machine.step(-v, v, truth)
        out[k], angle[k] = truth[:, 1], start + truth[:, 0]
        start = machine.last_reading.true_angle_rad
    predicted = CUTTERHEAD_RATIO * model.simulate_um(u)           # cutterhead, at k Ts + tau_j
    keep = slice(100, None)                                        # past the start transient
    y, p, th = out[keep].ravel(), predicted[keep].ravel(), angle[keep].ravel()
    basis = _harmonics(th)                                         # run-out and residual imbalance
    resid = (y - p) - basis @ np.linalg.lstsq(basis, y - p, rcond=None)[0]
    assert np.std(resid) < 0.15 * np.std(y)                       # hysteresis (slow offsets) included

    # between the samples: the motion beyond a straight line through the sample values
    t = np.arange(1, y.size + 1)
    at = (t % rows) == 0

    def between(x):
        return (x - np.interp(t, t[at], x[at]))[rows:-rows]

    y_dev, p_dev = between(y), between(p)
    assert np.std(y_dev) > 0.05 * np.std(y)                        # there is motion between the samples
    assert np.std(y_dev - p_dev) < 0.05 * np.std(y_dev)            # and the model predicts it (~2 %)


def test_tracking_on_family_plants_meets_the_bar_beside_the_thesis_structure():
    out = family_runs.run_plant("tracking", 7, speeds=(5000.0,))     # the worst plant and speed in 1-20
    run = out["runs"][0]
    assert run["average_error_pct"] < family_runs.BARS["tracking"]["bar"]
    assert run["thesis_structure"]["average_error_pct"] > 5 * run["average_error_pct"]
    assert out["identification"]["inter_sample"]["fit_pct"] > 90.0
    summary = family_runs.summarise("tracking", [out])
    assert summary["controller"]["meets_bar"] and summary["controller"]["worst_plant_seed"] == 7
    assert math.isclose(summary["controller"]["median"], run["average_error_pct"])


def test_lockstep_ramps_the_set_points_with_the_linear_hold():
    """In-process the driver core writes each answer once a period and the machine's own hold ramps it."""
    machine = SimulatedSpindle(SpindleConfig(preset="rig", hold="linear"), seed=0)
    applied = []
    hyst = machine.piezo._hyst
    apply = hyst.apply
    hyst.apply = lambda v: (applied.append(tuple(v)), apply(v))[1]   # the set-points at every sub-step

    class Constant:
        def update(self, sample):
            return Command(sample.sample_index, -20.0, 20.0, False)

    LockStep(SimulatorInterface(machine, probe_oversampling=10)).run(2, Constant())
    assert np.allclose([d for _, d in applied], np.r_[np.arange(1, 11) * 2.0, np.full(10, 20.0)])
    assert np.allclose([b for b, _ in applied], [-d for _, d in applied])


def test_imbalance_on_plant_11_at_5000_rpm_with_the_linear_hold():
    """Plant 11 cannot reach the 95 % bar with a zero-order hold at 1 kHz (its floor,
    ``hold_floor_reduction_pct``, is 94.7 %); with the linear hold the same controller does, and no
    better than that hold's floor."""
    out = family_runs.run_plant("imbalance", 11, speeds=(5000.0,), hold="linear")
    reduction = out["runs"][0]["reduction_pct"]
    floor = hold_floor_reduction_pct(draw_family_plant(11), 5000.0, "linear")
    assert family_runs.BARS["imbalance"]["bar"] <= reduction <= floor
    assert hold_floor_reduction_pct(draw_family_plant(11), 5000.0, "zoh") < family_runs.BARS["imbalance"]["bar"]
    assert out["hold"] == "linear"


@pytest.mark.parametrize("text, expected", [("1-3", [1, 2, 3]), ("4", [4]), ("1,5-6,5", [1, 5, 6])])
def test_plant_seed_lists(text, expected):
    assert family_runs.parse_plant_seeds(text) == expected


@pytest.mark.parametrize("text, message", [("3-1", "runs backwards"), ("a", "expected seeds >= 0"),
                                           ("-2", "expected seeds >= 0"), ("0-5000", "more than 1000")])
def test_bad_plant_seed_lists_are_refused(text, message):
    with pytest.raises(family_runs.FamilyError, match=message):
        family_runs.parse_plant_seeds(text)
