"""Secondary quality loop core: dynamic run-out from marks (ECAT geometry), gate, update, hidden knives."""
import math
from dataclasses import replace

import numpy as np
import pytest

from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
from vision_ps import camera_sim as cs
from vision_ps import marks as mk
from vision_ps import photometric as ph
from vision_ps.registration import exposure_offset_mm, image_to_workpiece_mm
from vision_ps.secondary_loop import (LoopConfig, estimate_dynamic_runout, marks_from_measurement,
                                      marks_from_surface, pass_schedule, update_reference)

pytestmark = pytest.mark.unit

COUNTS = (60, 560, 1060, 1560)            # Table 8.7
BOTTOMS = 2 * np.pi * np.array(COUNTS) / 2000
RPM, FEED = 1000.0, 400.0 / 3.0           # 2 mm pitch (section 8.4)
RC = mk.curvature_radius_mm(60.0, FEED, RPM)


def _cut(runout_um, revs=6, counts=COUNTS, rpm=RPM, feed=FEED):
    """ECAT surface of a cutterhead with these run-outs (+ = proud) and its encoder log: knife 1 is
    lowest a quarter turn after t = 0 (the ECAT clock), table = v t (the workpiece frame)."""
    bottoms = 2 * np.pi * np.array(counts) / 2000
    rel = [(b - bottoms[0]) % (2 * np.pi) for b in bottoms]
    surf = simulate_surface(CuttingParams(tuple(60.0 + e * 1e-3 for e in runout_um), feed, rpm), revs=revs,
                            knife_angles_rad=rel)
    period = 60.0 / rpm
    t = np.arange(-2 * period, (revs + 3) * period, 1e-3)
    table = feed * t
    angle = 2 * np.pi * rpm / 60.0 * (t - period / 4) + bottoms[0]
    return surf, pass_schedule(table, angle, bottoms), table, angle


def test_exact_ecat_marks_give_the_runouts():
    """Cusp equation c = (x_a + x_b)/2 + R_c (d_a - d_b)/s on exact ECAT marks: Table 8.7 and a random set
    recovered to 0.01 um, both from the cusps and from the mark bottoms."""
    for runout in ((0.0, -12.0, -2.0, 1.0), (0.0, 3.1, -4.7, 2.2)):
        surf, passes, *_ = _cut(runout)
        est = estimate_dynamic_runout(marks_from_surface(surf), passes, 4, 0, RC)
        assert est.confident, est.reasons
        np.testing.assert_allclose(est.runout_um, runout, atol=0.01)
        np.testing.assert_allclose(est.from_cusps_um, runout, atol=0.01)
        np.testing.assert_allclose(est.from_heights_um, runout, atol=0.01)
        assert est.cusp_rms_mm < 1e-4 and abs(est.registration_mm) < 1e-4 and est.hidden_knives == ()


def test_cat_width_relation():
    """Widths follow S_i = p + (R_c / p)(2 d_i - d_(i-1) - d_(i+1)) (the cusp equation differenced)."""
    d = np.array([0.0, -12.0, -2.0, 1.0])
    surf, *_ = _cut(tuple(d))
    w = np.array([np.mean(surf.marks.width_mm[surf.marks.knife == k]) for k in range(4)])
    p = 2.0
    cat = p + RC / p * 1e-3 * (2 * d - np.roll(d, 1) - np.roll(d, -1))
    np.testing.assert_allclose(w, cat, atol=0.003)


def test_update_gain_step_limit_revision_and_reference_knife():
    surf, passes, *_ = _cut((0.0, -12.0, -2.0, 1.0))
    est = estimate_dynamic_runout(marks_from_surface(surf), passes, 4, 0, RC)
    cfg = LoopConfig(gain=0.5, step_limit_um=4.0)
    upd = update_reference((0.0, 0.0, 0.0, 0.0), 0, 7, est, cfg)
    assert upd.applied and upd.revision == 8 and upd.runout_um[0] == 0.0
    np.testing.assert_allclose(upd.step_um, [0.0, -4.0, -1.0, 0.5], atol=0.01)   # -6 clipped to -4
    assert not upd.converged
    # the reference knife stays 0 even if the caller's reference had drifted
    upd2 = update_reference((0.3, -8.0, -1.0, 0.5), 0, 1, est, cfg)
    assert upd2.runout_um[0] == 0.0
    # a reach clips the result
    upd3 = update_reference((0.0, 0.0, 0.0, 0.0), 0, 1, est, LoopConfig(step_limit_um=20.0), max_abs_runout_um=10.0)
    assert upd3.runout_um[1] == pytest.approx(-10.0)
    # converged when every estimate is below converged_um
    surf, passes, *_ = _cut((0.0, 0.05, -0.05, 0.02))
    est = estimate_dynamic_runout(marks_from_surface(surf), passes, 4, 0, RC)
    assert update_reference((0.0, -12.0, -2.0, 1.0), 0, 3, est).converged


def test_hidden_knife_is_bounded_and_pushed_down_by_the_step_limit():
    """Knife 2 recessed by 45 um at 2 mm pitch leaves no mark (its neighbours meet above it); its run-out is
    bounded (recessed by at least what hides it, about (2p)^2 / (8 R_c) = 33 um), the others are still
    measured across the gap, and the update lowers knife 2 by the step limit."""
    runout = (0.0, -45.0, -2.0, 1.0)
    surf, passes, *_ = _cut(runout)
    assert 1 not in surf.visible_knives  # 0-based
    est = estimate_dynamic_runout(marks_from_surface(surf), passes, 4, 0, RC)
    assert est.hidden_knives == (1,) and est.confident, est.reasons
    assert math.isnan(est.runout_um[1])
    assert runout[1] <= est.bound_um[1] < -25.0
    np.testing.assert_allclose([est.runout_um[k] for k in (0, 2, 3)], [0.0, -2.0, 1.0], atol=0.02)
    cfg = LoopConfig(step_limit_um=5.0)
    upd = update_reference((0.0, -10.0, -2.0, 1.0), 0, 2, est, cfg)
    assert upd.applied and upd.step_um[1] == pytest.approx(-5.0) and upd.revision == 3 and not upd.converged
    assert "hidden" in upd.reason


def test_hidden_reference_knife_makes_the_others_at_least_proud():
    runout = (0.0, 45.0, 47.0, 44.0)                  # knife 1 (the reference) recessed by ~45 um
    surf, passes, *_ = _cut(runout)
    assert 0 not in surf.visible_knives  # 0-based
    est = estimate_dynamic_runout(marks_from_surface(surf), passes, 4, 0, RC)
    assert est.hidden_knives == (0,) and est.runout_um[0] == 0.0
    assert all(25.0 < est.runout_um[k] <= runout[k] + 0.02 for k in (1, 2, 3))
    upd = update_reference((0.0, 0.0, 0.0, 0.0), 0, 1, est)
    assert upd.runout_um[0] == 0.0 and all(s > 0 for s in upd.step_um[1:])


def test_gate_too_few_marks_keeps_the_reference():
    surf, passes, *_ = _cut((0.0, -3.0, -2.0, 1.0), revs=2)
    m = marks_from_surface(surf)
    one_rev = passes.select(m.left_mm[0] - 0.5, m.left_mm[0] + 7.9)          # a single revolution
    est = estimate_dynamic_runout(m, one_rev, 4, 0, RC)
    assert not est.confident
    upd = update_reference((0.0, -3.0, -2.0, 1.0), 0, 4, est)
    assert not upd.applied and upd.revision == 4 and upd.runout_um == (0.0, -3.0, -2.0, 1.0)
    assert upd.reason.startswith("gate:")


def test_gate_inconsistent_cusps_and_heights_keeps_the_reference():
    surf, passes, *_ = _cut((0.0, -3.0, -2.0, 1.0))
    m = marks_from_surface(surf)
    bad = m.with_columns(bottom_um=m.bottom_um + np.where(m.knife == 2, 3.0, 0.0))
    est = estimate_dynamic_runout(bad, passes, 4, 0, RC)
    assert not est.confident and any("differ" in r for r in est.reasons)
    assert not update_reference((0.0, -3.0, -2.0, 1.0), 0, 4, est).applied
    # cusps that do not follow the knife geometry (marks jittered by 0.05 mm)
    rng = np.random.default_rng(0)
    jit = rng.normal(0, 0.05, m.left_mm.size + 1)
    noisy = m.with_columns(left_mm=m.left_mm + jit[:-1], right_mm=m.right_mm + jit[1:])
    est = estimate_dynamic_runout(noisy, passes, 4, 0, RC, LoopConfig(cusp_join_tolerance_mm=1.0,
                                                                       use_heights=False))
    assert not est.confident and any("residual" in r for r in est.reasons)


def test_camera_measured_marks_give_the_runouts():
    """Through the camera simulation (beech, 12-bit, moving at the feed speed), DPS and the encoder
    attribution: within 0.15 um of the run-outs."""
    runout = (0.0, -3.0, 1.5, -1.0)
    surf, passes, table, angle = _cut(runout, revs=11)
    x, h = resample_uniform(surf, 0.01)
    cam0 = cs.CameraConfig()
    cam = cs.CameraConfig(height_px=256, bits=12, px_per_count=cam0.px_per_mm * 0.01)
    te, gain = 0.375e-3, 8.5
    scene = cs.make_scene(x, h, camera=cam, species="beech", exposure_s=te, gain_db=gain, seed=3)
    view = 150.0
    sim = cs.CameraSim(scene, cam, view_offset_mm=view, seed=4)
    step = cs.trigger_step_counts(FEED, cam)
    shift = step * cam.px_per_count
    off = exposure_offset_mm(FEED, te, cam.trigger_latency_s)
    cx = cam.principal[0]
    table1 = 0.5 * (x[0] + x[-1]) + view + (0.5 * (cam.width_px - 1 - shift) - cx) / cam.px_per_mm
    e1 = int(round((table1 - off) / cam.mm_per_count))
    f1 = sim.frame(e1, 0, speed_mm_s=FEED, exposure_s=te, gain_db=gain)
    f2 = sim.frame(e1 + step, 1, speed_mm_s=FEED, exposure_s=te, gain_db=gain)
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, radius_mm=60.0, cut_feed_mm_s=FEED, rpm=RPM, pitch_mm=2.0)
    res = ph.Reconstructor(cfg, f1.image.shape).pair(f1.image, f2.image, shift)

    def to_w(xi):
        return image_to_workpiece_mm(xi, e1 * cam.mm_per_count + off, view, cx, cam.px_per_mm)

    knives, *_ = mk.attribute_marks(to_w(res.marks.vertex_mm), table, angle, BOTTOMS)
    m = marks_from_measurement(res.marks, knives, to_w)
    assert len(m) >= 18 and set(m.knife.tolist()) == {0, 1, 2, 3}
    sel = passes.select(float(m.left_mm.min()), float(m.right_mm.max()))
    est = estimate_dynamic_runout(m, sel, 4, 0, RC)
    assert est.confident, est.reasons
    np.testing.assert_allclose(est.runout_um, runout, atol=0.15)
    assert est.cusp_rms_mm < 0.01


def test_config_is_validated():
    with pytest.raises(ValueError, match="gain"):
        LoopConfig(gain=0.0)
    with pytest.raises(ValueError, match="step_limit_um"):
        LoopConfig(step_limit_um=-1.0)
    with pytest.raises(ValueError, match="reference_knife"):
        surf, passes, *_ = _cut((0.0, 1.0, 0.0, 0.0), revs=2)
        estimate_dynamic_runout(marks_from_surface(surf), passes, 4, 7, RC)
    assert replace(LoopConfig(), gain=0.5).gain == 0.5
