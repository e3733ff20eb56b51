"""``KnifePointTrim``: the knife-point error from the probe readings within the period, trimmed only
when a batch is steady and significant; nothing for noise alone or a transient; knives just after
the index are seen every revolution."""
import math

import numpy as np
import pytest

from spindle_control.controller_config import ControllerConfig, ControllerConfigError
from spindle_control.reference_schedule import TRIM_BATCH_REVS, KnifePointTrim

pytestmark = pytest.mark.unit

TS, M, RPM = 1e-3, 10, 5000.0
OMEGA = 2 * math.pi * RPM / 60.0
KNIVES = np.array([0.05, 0.05 + math.pi / 2, 0.05 + math.pi, 0.05 + 1.5 * math.pi])   # the first just after the index
TARGETS = np.array([0.0, 4.0, 6.0, 3.0])


def _run(trim, revs, signal, rng, noise_um=0.05):
    """Feed ``revs`` revolutions of probe readings y = signal(angle, rev) + noise, 10 per period;
    update at every index crossing, as the controller does.  Returns the trims after each update."""
    theta, rev, out = 0.3, 0, []
    sub = np.arange(1, M + 1) / M
    while rev < revs:
        nxt = theta + OMEGA * TS
        if nxt >= 2 * math.pi:
            nxt -= 2 * math.pi
            rev += 1
            trim.update()
            out.append(trim.trim_um.copy())
        ang = theta + OMEGA * TS * sub
        y = signal(np.mod(ang, 2 * math.pi), rev) + rng.normal(0.0, noise_um, M)
        trim.observe(nxt, OMEGA, TS, y)
        theta = nxt
    return np.array(out)


def _at_knives(values):
    """A smooth periodic signal through ``values`` at the knives (harmonics 0..2 of four points)."""
    h = np.arange(3)
    basis = np.column_stack([np.cos(np.outer(KNIVES, h)), np.sin(np.outer(KNIVES, h[1:2]))])
    coef = np.linalg.solve(basis, values)
    return lambda a: np.column_stack([np.cos(np.outer(a, h)), np.sin(np.outer(a, h[1:2]))]) @ coef


def test_a_steady_knife_error_is_trimmed_and_noise_alone_is_not():
    bias = np.array([0.0, 0.3, -0.2, 0.1])                # the plant misses the targets by this
    rng = np.random.default_rng(0)
    trim = KnifePointTrim(KNIVES, TARGETS, 1.0, settle_revs=5)
    f = _at_knives(TARGETS + bias)
    trims = _run(trim, 5 + 3 * TRIM_BATCH_REVS, lambda a, r: f(a), rng)
    expected = -(bias - bias.mean())                      # target - y, less the common level
    assert np.allclose(trims[-1], expected, atol=0.03)
    quiet = KnifePointTrim(KNIVES, TARGETS, 1.0, settle_revs=5)
    g = _at_knives(TARGETS)
    assert not np.any(_run(quiet, 5 + 6 * TRIM_BATCH_REVS, lambda a, r: g(a), rng))


def test_a_transient_is_not_trimmed():
    """The error decays from batch to batch (the learning still settling): no step."""
    rng = np.random.default_rng(1)
    trim = KnifePointTrim(KNIVES, TARGETS, 1.0, settle_revs=0)
    f = _at_knives(TARGETS + np.array([0.0, 1.0, -1.0, 0.5]))
    g = _at_knives(TARGETS)
    trims = _run(trim, 4 * TRIM_BATCH_REVS, lambda a, r: g(a) + (f(a) - g(a)) * 0.85 ** r, rng)
    assert not np.any(trims[:3 * TRIM_BATCH_REVS])


@pytest.mark.parametrize("seed", (0, 2, 4, 5, 6, 7))     # the seeds where the plain agreement test stepped
def test_a_large_scattered_transient_is_not_trimmed(seed):
    """An error of micrometres that scatters from revolution to revolution and halves from one batch
    to the next (a real-time start-up under load): both batches are significant and agree within the
    first one's large standard error, but it is no steady error, and no step is taken."""
    rng = np.random.default_rng(seed)
    trim = KnifePointTrim(KNIVES, TARGETS, 1.0, settle_revs=0)
    bias = np.array([0.0, 3.0, -2.0, 4.0])
    f, g = _at_knives(TARGETS + bias), _at_knives(TARGETS)
    n = TRIM_BATCH_REVS
    size = np.r_[2.0 + 1.5 * rng.standard_normal(n), 1.0 + 0.05 * rng.standard_normal(n), np.zeros(n)]
    trims = _run(trim, 2 * n + 1, lambda a, r: g(a) + (f(a) - g(a)) * size[r], rng)
    assert not np.any(trims)


def test_the_gain_is_validated():
    assert ControllerConfig().knife_trim_gain == 1.0
    ControllerConfig(knife_trim_gain=0.0)                  # off
    with pytest.raises(ControllerConfigError, match="knife_trim_gain"):
        ControllerConfig(knife_trim_gain=1.5)
