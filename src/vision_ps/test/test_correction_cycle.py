"""The secondary loop's pass logic (correction_cycle) and the joined encoder log, on exact ECAT marks."""
import math

import numpy as np
import pytest

from plant_sim.ecat import CuttingParams, simulate_surface
from vision_ps.correction_cycle import CorrectionCycle, CycleConfig
from vision_ps.encoder_log import EncoderLog
from vision_ps.secondary_loop import LoopConfig, marks_from_surface

pytestmark = pytest.mark.unit

COUNTS = (60, 560, 1060, 1560)            # Table 8.7
BOTTOMS = tuple(2 * np.pi * np.array(COUNTS) / 2000)
RPM, FEED = 1000.0, 400.0 / 3.0           # 2 mm pitch
REV_MM = FEED * 60.0 / RPM
TRUE = (0.0, -12.0, -2.0, 1.0)


def _cut(effective_um, revs=8):
    """Exact marks of knives whose effective run-outs are ``effective_um`` (true minus what the
    compensation moves them), and the encoder log of that cut (table = v t, knife 1 lowest a
    quarter turn after t = 0)."""
    rel = [(b - BOTTOMS[0]) % (2 * np.pi) for b in BOTTOMS]
    surf = simulate_surface(CuttingParams(tuple(60.0 + e * 1e-3 for e in effective_um), FEED, RPM), revs=revs,
                            knife_angles_rad=rel)
    period = 60.0 / RPM
    t = np.arange(-2 * period, (revs + 3) * period, 1e-3)
    return marks_from_surface(surf), FEED * t, 2 * np.pi * RPM / 60.0 * (t - period / 4) + BOTTOMS[0]


def _cycle(**kw):
    cfg = dict(knife_count=4, knife_bottom_angles_rad=BOTTOMS, radius_mm=60.0, settle_revs=0.0, sample_revs=6.0)
    cfg.update(kw)
    return CorrectionCycle(CycleConfig(**cfg))


def _feed(cycle, marks):
    return cycle.add_marks(marks.knife, marks.left_mm, marks.right_mm, marks.bottom_um)


def test_passes_converge_on_a_machine_that_tracks_its_reference():
    """The loop alone: each pass the knives cut at true - reference; the static reference is 3 um off."""
    cyc = _cycle()
    reference = (0.0, -9.5, -4.0, 3.2)
    cyc.on_reference(reference, 0, 1)
    assert cyc.phase == "waiting_for_controller"
    residuals = []
    for _ in range(5):
        cyc.on_controller(cyc.revision, True, -1e9, REV_MM)       # the controller switched it in
        assert cyc.phase == "settling"
        effective = tuple(t - r for t, r in zip(TRUE, cyc.runout_um))
        marks, table, angle = _cut(effective)
        assert _feed(cyc, marks) == len(marks) and cyc.phase == "collecting"
        assert _feed(cyc, marks) == 0                              # the same marks again count once
        assert cyc.ready(REV_MM)
        result = cyc.step(table, angle, FEED, RPM)
        residuals.append(max(abs(t - r) for t, r in zip(TRUE, result.runout_um)))
        if result.update.converged:
            break
        assert result.update.applied and cyc.phase == "waiting_for_controller"
        assert cyc.revision == result.revision + 1 and cyc.runout_um == result.update.runout_um
    assert residuals[0] == pytest.approx(2.5, abs=1e-9)            # knife 2: -12 true, -9.5 measured
    assert cyc.phase == "converged" and len(residuals) <= 3 and residuals[-1] < 0.1
    assert cyc.results[-1].update.converged and not cyc.results[-1].estimate.reasons


def test_marks_before_settling_and_from_other_references_do_not_count():
    cyc = _cycle(settle_revs=2.0)
    marks, table, angle = _cut((0.0, -1.0, 0.5, 0.2))
    assert _feed(cyc, marks) == 0                                   # no reference yet
    cyc.on_reference((0.0, 0.0, 0.0, 0.0), 0, 4)
    assert _feed(cyc, marks) == 0                                   # not in use yet
    cyc.on_controller(3, True, float(marks.left_mm[0]), REV_MM)     # the controller still runs revision 3
    assert cyc.phase == "waiting_for_controller"
    cyc.on_controller(4, True, float(marks.left_mm[0]), REV_MM)
    n = _feed(cyc, marks)
    start = float(marks.left_mm[0]) + 2.0 * REV_MM
    assert n == int(np.sum(marks.left_mm >= start)) and 0 < n < len(marks)
    cyc.on_controller(4, False, 0.0, REV_MM)                        # a fault: this stretch is void
    assert cyc.phase == "waiting_for_controller" and not cyc.ready(REV_MM)


def test_own_reference_coming_back_is_not_a_restart_and_others_rebase():
    cyc = _cycle()
    cyc.on_reference((0.0, -12.0, -2.0, 1.0), 0, 1)
    cyc.on_controller(1, True, 0.0, REV_MM)
    cyc.on_reference((0.0, -12.0, -2.0, 1.0), 0, 1)                 # the latched copy again
    assert cyc.phase == "settling"
    cyc.on_reference((0.0, -11.0, -2.0, 1.0), 0, 7)                 # the operator's new static values
    assert cyc.phase == "waiting_for_controller" and cyc.revision == 7 and cyc.latest_revision == 7


def test_bad_references_and_configs_are_refused_with_the_reason():
    cyc = _cycle()
    with pytest.raises(ValueError, match="3 run-outs.*4 knives"):
        cyc.on_reference((0.0, 1.0, 2.0), 0, 2)
    with pytest.raises(ValueError, match="non-finite"):
        cyc.on_reference((0.0, math.nan, 2.0, 1.0), 0, 2)
    assert cyc.phase == "no_reference"
    with pytest.raises(ValueError, match="knife_count"):
        _cycle(knife_count=1, knife_bottom_angles_rad=(0.0,))
    with pytest.raises(ValueError, match="one angle per knife"):
        _cycle(knife_bottom_angles_rad=(0.0, 1.0))
    with pytest.raises(ValueError, match="sample_revs"):
        _cycle(sample_revs=0.5)
    with pytest.raises(ValueError, match="max_abs_runout_um"):
        _cycle(max_abs_runout_um=-1.0)


def test_gate_refusal_keeps_the_reference_and_measures_again():
    """Marks of one knife only cannot compare knives: refused, same revision, a new collection."""
    cyc = _cycle(sample_revs=2.0, loop=LoopConfig())
    cyc.on_reference(TRUE, 0, 1)
    cyc.on_controller(1, True, -1e9, REV_MM)
    marks, table, angle = _cut((0.0, 0.0, 0.0, 0.0))
    one = marks.knife == 0
    cyc.add_marks(marks.knife[one], marks.left_mm[one], marks.right_mm[one], marks.bottom_um[one])
    result = cyc.step(table, angle, FEED, RPM)
    assert not result.update.applied and "need two" in result.update.reason
    assert cyc.revision == 1 and cyc.phase == "collecting"
    hi = result.window_mm[1]
    assert _feed(cyc, marks) == int(np.sum(marks.left_mm >= hi))   # only marks after the refused stretch


def test_encoder_log_joins_by_sample_index_and_restarts_with_the_plant():
    log = EncoderLog(1000)
    assert log.table_and_angle() is None
    for k in range(10):
        log.add_spindle(k, k >= 2, 1, 0.1 * k)                     # absolute angle from sample 2 on
        if k % 2 == 0:
            log.add_feed(k, 1.0 * k)
    log.add_spindle(5, True, 1, 99.0)                               # out of order: dropped
    log.add_feed(8, 123.0)                                          # duplicate index: dropped
    table, angle = log.table_and_angle()
    np.testing.assert_allclose(table, np.arange(2.0, 9.0))
    np.testing.assert_allclose(angle, 0.1 * np.arange(2, 9))      # revolution 1 = the first after the index
    small = EncoderLog(4)                                           # a full ring keeps the newest, in order
    for k in range(11):
        small.add_spindle(k, True, 1, 0.01 * k)
        small.add_feed(k, 0.5 * k)
    table, angle = small.table_and_angle()
    np.testing.assert_allclose(table, 0.5 * np.arange(7, 11))
    np.testing.assert_allclose(angle, 0.01 * np.arange(7, 11))
    back = EncoderLog(100)                                          # the table settling back a hair
    for k, x in enumerate([0.0, 1.0, 2.0, 1.99, 2.5, 3.0]):
        back.add_spindle(k, True, 1, 0.1 * k)
        back.add_feed(k, x)
    table, angle = back.table_and_angle()
    np.testing.assert_allclose(table, [0.0, 1.0, 2.0, 2.5, 3.0])
    assert np.all(np.diff(angle) > 0)
    log.add_feed(0, 0.0)                                            # sample index went back: a new run
    assert log.restarts == 1 and log.table_and_angle() is None
    with pytest.raises(ValueError, match="max_samples"):
        EncoderLog(1)

