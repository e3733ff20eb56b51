"""Cuttermarks of sampled profiles: widths, heights, absolute scale, eq. 8.2, R_max, knives."""
import math

import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import marks as mk
from vision_ps import photometric as ph

pytestmark = pytest.mark.unit

PX_MM = 1292 / 52.0  # new camera, Appendix A field of view

# (radii, feed, rpm, vib_um, per_rev): a plain finish, a proud knife, Table 3.2 (six knives,
# two proud), Table 3.4 (vibration), Table 3.3 (two knives, vibration) and the section 5.3
# defect (13 um vibration: one knife vanishes, two leave 0.5 mm marks on the flanks of 3 mm ones).
CASES = {
    "plain": ((60.0,), 100.0, 3000.0, 0.0, 1.0),
    "proud": ((60.0, 60.003), 200.0, 3000.0, 0.0, 1.0),
    "table_3_2": ((70, 70, 70.003, 70, 70.002, 70), 768.0, 4800.0, 0.0, 1.0),
    "table_3_4": ((60.0,) * 4, 300.0, 3000.0, 4.0, 1.0),
    "table_3_3": ((75.0, 75.0), 150.0, 3000.0, 3.0, 1.0),
    "section_5_3": ((75.0,) * 4, 200.0, 3000.0, 13.0, 1.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_marks_of_exact_profiles_follow_the_ecat_convention(sims, case):
    """Sampled at the camera's pixel spacing, the marks equal plant_sim's (same convention:
    cusp-to-cusp width, mean cusp height above the lowest point), hidden knives included."""
    radii, feed, rpm, vib, per_rev = CASES[case]
    surf, x, h = sims.ecat_profile(radii, feed, rpm, 60.0, vib, per_rev)
    xs = np.arange(x[0], x[-1], 1.0 / PX_MM)
    m = mk.extract_marks(xs, surf.geometry.heights_um(xs))
    t = surf.marks
    idx, ok = sims.match_marks(m.x_mm, t.x_mm)
    assert ok.all()
    assert len(m) >= t.knife.size - 2  # only the partial marks at the ends are missing
    np.testing.assert_allclose(m.width_mm, t.width_mm[idx], atol=0.02)
    np.testing.assert_allclose(m.height_um, t.height_um[idx], rtol=0.03, atol=0.05)


@pytest.mark.parametrize("case", ["plain", "proud", "table_3_4", "section_5_3"])
def test_camera_marks_with_absolute_scale(sims, case):
    """Through the camera (oak texture, 20 % of the light scattered under the surface, so the
    nominal eq. 4.7 heights are 20 % low): with the knife radius the scale comes back from the
    marks' curvature, widths within 0.05 mm and heights within 10 % of the ground truth."""
    radii, feed, rpm, vib, per_rev = CASES[case]
    cam, scene, surf, x, h = sims.rig("oak", radii, feed, rpm, 256, diffuse_fraction=0.2,
                                      vib_um=vib, per_rev=per_rev, seed=5)
    sim = cs.CameraSim(scene, cam, seed=6)
    f1, f2 = sim.frame(0, 0, table_mm=40.0), sim.frame(0, 1, table_mm=40.0)
    pitch = feed / (len(radii) * rpm / 60)
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, radius_mm=float(np.mean(radii)),
                      cut_feed_mm_s=feed, rpm=rpm, pitch_mm=pitch)
    res = ph.Reconstructor(cfg, f1.image.shape).pair(f1.image, f2.image, 0.0)
    assert res.height_units == "um"
    assert res.scale == pytest.approx(1 / 0.8, rel=0.02)
    xw = sim.workpiece_x_mm(res.marks.x_mm, 40.0)
    t = surf.marks
    idx, ok = sims.match_marks(xw, t.x_mm)
    assert ok.all() and len(res.marks) >= 10
    np.testing.assert_allclose(res.marks.width_mm, t.width_mm[idx], atol=0.05)
    np.testing.assert_allclose(res.marks.height_um, t.height_um[idx], rtol=0.10)
    # Without the radius the same pair is only normalised, as in the thesis.
    plain = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm), f1.image.shape)
    norm = plain.pair(f1.image, f2.image, 0.0)
    assert norm.height_units == "normalised" and norm.rmax_um is None
    assert norm.height.min() == pytest.approx(-1) and norm.height.max() == pytest.approx(1)


def test_mark_curvature_is_the_ecat_radius():
    """Near its lowest point a mark has radius R (1 + v / (w R))^2, not R: checked on an exact
    trochoid with a large v / (w R) (6.5 %), where the two differ clearly."""
    from plant_sim.ecat import CuttingParams, simulate_surface
    surf = simulate_surface(CuttingParams((50.0,), 100.0, 600.0), revs=6)
    xs = np.arange(surf.x_mm[0], surf.x_mm[-1], 0.01)
    m = mk.extract_marks(xs, surf.geometry.heights_um(xs), fit_fraction=0.2)
    rc = mk.curvature_radius_mm(50.0, 100.0, 600.0)
    assert rc == pytest.approx(50.0 * (1 + 100.0 / (2 * math.pi * 10 * 50.0)) ** 2)
    np.testing.assert_allclose(1e3 / m.curvature_um_per_mm2, rc, rtol=0.005)
    assert abs(1e3 / np.median(m.curvature_um_per_mm2) - 50.0) > 2.0
    assert mk.curvature_radius_mm(50.0) == 50.0


def test_height_scale_needs_usable_curvature():
    empty = mk.extract_marks(np.arange(5.0), np.zeros(5))
    assert len(empty) == 0
    assert all(math.isnan(v) for v in mk.height_scale(empty, 60.0))
    with pytest.raises(ValueError, match="radius"):
        mk.curvature_radius_mm(-1.0)


def test_width_sd_is_equation_8_2(thesis):
    """SD = sqrt(mean((S_i - S)^2)) about the desired pitch S; vanished marks count as 0."""
    assert mk.width_sd_mm([1.9, 2.1], 2.0) == pytest.approx(0.1)
    assert mk.width_sd_mm([1.0, 3.0]) == pytest.approx(1.0)  # about the mean width
    assert mk.width_sd_mm([2.0, 2.0, 2.0], 2.0, expected_count=4) == pytest.approx(1.0)
    # Table 8.8 prints 4 of the 12 widths its SD is taken over (S = 2 mm): a repeating pattern
    # of the printed four reproduces its first two rows to 0.03 mm; the 4000 rpm row (0.135
    # from its printed widths against 0.25) cannot come from them.
    rows = {r[0]: r for r in thesis["table_8_8_quality"]["rows"]}
    for name in ("uncompensated 1000 rpm", "compensated 1000 rpm"):
        widths, sd = rows[name][2:6], rows[name][6]
        assert mk.width_sd_mm(widths * 3, 2.0) == pytest.approx(sd, abs=0.03)
    widths, sd = rows["compensated 4000 rpm"][2:6], rows["compensated 4000 rpm"][6]
    assert abs(mk.width_sd_mm(widths * 3, 2.0) - sd) > 0.1


def test_rmax_is_peak_to_valley():
    assert mk.rmax([0.0, 3.0, -1.5, np.nan]) == 4.5
    assert math.isnan(mk.rmax([]))


def _ecat_log(params, duration_s, knife1_bottom_rad):
    """Encoder log in the ECAT frame: table = v t; knife i is lowest at angle a_i + knife 1's."""
    omega = 2 * math.pi * params.rpm / 60
    t = np.linspace(0.0, duration_s, 50000)
    # ECAT: knife 1 points along -x at t = 0 and is lowest a quarter turn later.
    angle = np.mod(knife1_bottom_rad + omega * t - math.pi / 2, 2 * math.pi)
    return params.feed_mm_s * t, angle


def test_attribution_from_encoder_never_assumes_order():
    """Table 8.7's knife counts (4 knives, 2000-count encoder) with the section 5.3 vibration:
    one knife leaves no mark, so mark order is not knife order; the encoder still names every
    mark's knife (0-based)."""
    from plant_sim.ecat import CuttingParams, simulate_surface
    counts = [60, 560, 1060, 1560]
    bottoms = mk.knife_bottom_angles_from_counts(counts)
    angles = tuple(float(a) for a in np.mod(bottoms - bottoms[0], 2 * math.pi))
    params = CuttingParams((75.0,) * 4, 200.0, 3000.0, 13.0, 1.0)
    surf = simulate_surface(params, revs=6, knife_angles_rad=angles)
    t = surf.marks
    assert len(set(t.knife.tolist())) == 3
    table, angle = _ecat_log(params, 0.2, bottoms[0])
    # The lowest point of a mark on a flank is its cusp, not where its knife bottomed out:
    # attribute by the path vertex (for an ECAT mark: v * t_bottom, from the passes).
    *_, by_lowest_error_rad = mk.attribute_marks(t.x_mm, table, angle, bottoms)
    vert = _vertices(surf)
    knife, revolution, error_rad = mk.attribute_marks(vert, table, angle, bottoms)
    np.testing.assert_array_equal(knife, t.knife)
    np.testing.assert_array_equal(revolution, t.revolution)  # 0-based turns since the log start
    # Why the vertex: the flank marks' lowest points sit a quarter mark off their knife's bottom.
    assert np.nanmax(np.abs(by_lowest_error_rad)) > 10 * np.nanmax(np.abs(error_rad))
    # Sequential numbering would be wrong here.
    assert not np.array_equal(t.knife, np.arange(t.knife.size) % 4)


def _vertices(surf):
    geo = surf.geometry
    passes = geo.passes
    return passes.feed * passes.t_bottom[geo.idx]


def test_attribution_through_the_camera(sims):
    """Marks measured by the vision pipeline, mapped to workpiece x, attributed by the encoder."""
    radii, feed, rpm, vib, per_rev = CASES["section_5_3"]
    cam, scene, surf, x, h = sims.rig("beech", radii, feed, rpm, 256, vib_um=vib, seed=9)
    sim = cs.CameraSim(scene, cam, seed=9)
    f1, f2 = sim.frame(0, 0, table_mm=40.0), sim.frame(0, 1, table_mm=40.0)
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, pitch_mm=1.0)
    res = ph.Reconstructor(cfg, f1.image.shape).pair(f1.image, f2.image, 0.0)
    from plant_sim.ecat import CuttingParams
    params = CuttingParams(radii, feed, rpm, vib, per_rev)
    table, angle = _ecat_log(params, x[-1] / feed + 0.05, 0.0)
    bottoms = np.arange(4) * math.pi / 2
    got_knife, *_ = mk.attribute_marks(sim.workpiece_x_mm(res.marks.vertex_mm, 40.0), table, angle, bottoms)
    idx, ok = sims.match_marks(sim.workpiece_x_mm(res.marks.x_mm, 40.0), surf.marks.x_mm)
    assert ok.all() and len(res.marks) > 30
    np.testing.assert_array_equal(got_knife, surf.marks.knife[idx])


def test_attribution_rejects_bad_logs_and_flags_unknown_marks():
    table = np.linspace(0, 10, 100)
    ang = np.linspace(0, 20, 100)
    with pytest.raises(ValueError, match="increasing"):
        mk.attribute_marks([1.0], table[::-1], ang, [0.0])
    with pytest.raises(ValueError, match="same number"):
        mk.attribute_marks([1.0], table, ang[:50], [0.0])
    knife, revolution, _ = mk.attribute_marks([5.0, 50.0], table, ang, [0.0, math.pi])
    assert knife[1] == -1 and revolution[1] == -1  # outside the log
    tight_knife, *_ = mk.attribute_marks([5.0], table, ang, [0.0, math.pi], tolerance_rad=1e-6)
    assert tight_knife[0] == -1  # nowhere near a knife's lowest point
