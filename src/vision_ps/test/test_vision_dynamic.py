"""Dynamic photometric stereo against the static reference (section 4.7, Table 4.2) and its
robustness to registration mismatch (Figures 4.14-4.15)."""
import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import photometric as ph
from vision_ps import ps_equations as pse
from vision_ps.integration import detrend
from vision_ps.registration import exposure_offset_mm

pytestmark = pytest.mark.unit

# Table 4.2 samples: species -> (knife radii, cutting feed, rpm).  Beech: single-knife finish;
# oak: two-knife finish with one proud knife (section 4.7); widths as in Table 4.2 (spruce 1.5).
SAMPLES = {
    "beech": ((60.0,), 100.0, 3000.0),        # 2.0 mm
    "oak": ((60.0, 60.003), 200.0, 3000.0),   # 2.0 mm, knife 2 proud by 3 um
    "ramin": ((60.0,), 125.0, 3000.0),        # 2.5 mm
    "spruce": ((60.0,), 75.0, 3000.0),        # 1.5 mm
}
# Error budget.  50 mm/s: the chapter-4 conveyor, belt slip 1 % (sd) of the travel between the
# two triggers.  500 mm/s: the planer's ball-screw feed table (no slip, section 7.6); exposure
# 0.1 ms (blur 0.05 mm = 1.2 px) with +20 dB gain to keep the 8-bit frames exposed.  Both: the
# px/count calibration 0.1 % off, 1 us trigger jitter, shot/read noise, PRNU.
CASES = {50.0: dict(exposure_s=1e-3, gain_db=0.0, slip_sd_fraction=0.01),
         500.0: dict(exposure_s=1e-4, gain_db=20.0, slip_sd_fraction=0.0)}


@pytest.mark.parametrize("speed", sorted(CASES))
@pytest.mark.parametrize("species", sorted(SAMPLES))
def test_dynamic_matches_static_at_least_table_4_2(sims, thesis, species, speed):
    """Correlation (eq. 4.13) of the dynamic profile with the static one >= Table 4.2 and >= the
    98 % goal.  The simulation gives ~99-100 %: its error sources (noise, blur, slip, encoder
    calibration) are too small to reach the thesis' 87-96 %, which also contain what the thesis
    blames on the conveyor's jerky motion and cannot be derived from its stated parameters."""
    table = {row[0]: row[2] for row in thesis["table_4_2_dynamic_vs_static"]["rows"]}
    corr, shift, true_shift = sims.dynamic_vs_static(species, *SAMPLES[species], speed,
                                                     **CASES[speed])
    assert abs(shift - true_shift) > 0.01  # the registration really is imperfect
    assert corr >= table[species] / 100.0
    assert corr >= 0.98, (species, speed, corr)


def test_long_exposure_at_500_mm_s_blurs_but_still_matches(sims):
    """1 ms at 500 mm/s smears 12 px (a quarter of a 2 mm mark): lower, still usable."""
    short, *_ = sims.dynamic_vs_static("beech", (60.0,), 100.0, 3000.0, 500.0, 1e-4, 20.0)
    long_, *_ = sims.dynamic_vs_static("beech", (60.0,), 100.0, 3000.0, 500.0, 1e-3, 0.0)
    assert long_ < short
    assert long_ > 0.95


def test_belt_slip_degrades_registration(sims):
    """Section 4.7: belt slippage makes the encoder overstate the travel; the registration error
    is slip x D (4 px per % at 500 mm/s) and the correlation falls as slip grows."""
    got = [sims.dynamic_vs_static("oak", (60.0, 60.003), 200.0, 3000.0, 500.0, 1e-4, 20.0,
                                  slip_fraction=s, seed=11)[0] for s in (0.0, 0.01, 0.03)]
    assert got[0] > got[1] > got[2], got
    assert got[2] < 0.9


def _static_profiles(sims, px_per_mm_fov, width, pitch):
    cam, scene, *_ = sims.rig("beech", (60.0,), pitch * 50.0, 3000.0, 256, width=width,
                              fov_mm=px_per_mm_fov, seed=3)
    sim = cs.CameraSim(scene, cam, seed=4)
    f1, f2 = sim.frame(0, 0, table_mm=40.0), sim.frame(0, 1, table_mm=40.0)
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm)
    rec = ph.Reconstructor(cfg, f1.image.shape)
    return cfg, rec.column_profile(f1.image), rec.column_profile(f2.image), cam


def test_mismatch_robustness_follows_figures_4_14_4_15(sims, thesis):
    """Matched vs mismatched profiles: about 87 % at 8 px and 56 % at 15 px.

    A mismatch m turns eq. 4.7 into roughly the mean of p(x) and p(x + m), so the correlation is
    about cos(pi m / P) for a mark of P px.  The thesis' numbers need P ~ 50 px: a 2 mm mark at
    the new camera's 24.85 px/mm, which is what we test.  At the chapter-4 camera's own sampling
    (659 px over 52 mm = 12.67 px/mm) a 2 mm mark is 25 px and 8 px already costs about half the
    correlation, so Figures 4.14-4.15 do not follow from chapter 4's stated camera."""
    want = thesis["table_4_2_dynamic_vs_static"]["mismatch_corr_pct"]
    cfg, p1, p2, cam = _static_profiles(sims, 52.0, 1292, 2.0)
    curve = dict(ph.mismatch_curve(p1, p2, 0.0, [0, 2, 4, 8, 15, -8], cfg))
    assert curve[0.0] == pytest.approx(1.0)
    assert curve[8.0] == pytest.approx(want["8px"] / 100, abs=0.04)
    assert curve[15.0] == pytest.approx(want["15px"] / 100, abs=0.06)
    assert curve[8.0] == pytest.approx(curve[-8.0], abs=0.02)  # symmetric
    assert 1.0 > curve[2.0] > curve[4.0] > curve[8.0] > curve[15.0]
    cfg, p1, p2, cam = _static_profiles(sims, 52.0, 659, 2.0)
    old = dict(ph.mismatch_curve(p1, p2, 0.0, [8], cfg))
    assert cam.px_per_mm == pytest.approx(659 / 52)
    assert old[8.0] < 0.7  # the chapter-4 sampling: far below the thesis' 87 %


@pytest.mark.scenario
def test_full_frame_dynamic_pair_and_albedo(sims):
    """One full 1292 x 964 run: 12-bit frames at 500 mm/s, profile against the ground truth,
    marks, and the three-image albedo spread of moving frames (registered by the encoder)."""
    cam, scene, surf, x, h = sims.rig("oak", (60.0, 60.003), 200.0, 3000.0, 964, bits=12,
                                      exposure_s=1e-4, gain_db=20.0, seed=5)
    sim = cs.CameraSim(scene, cam, seed=6)
    step = cs.trigger_step_counts(500.0, cam)
    e1 = int(30.0 / cam.mm_per_count)
    frames = [sim.frame(e1 + k * step, k, speed_mm_s=500.0, exposure_s=1e-4, gain_db=20.0)
              for k in range(3)]
    img = frames[0].image
    assert img.shape == (964, 1292) and img.dtype == np.uint16 and img.max() <= 4095
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, radius_mm=60.0, cut_feed_mm_s=200.0, rpm=3000.0,
                      azimuths_deg=(0.0, 180.0, 150.0))
    rec = ph.Reconstructor(cfg, img.shape)
    shift = step * cam.px_per_count
    res = rec.pair(frames[0].image, frames[1].image, shift)
    xw = sim.workpiece_x_mm(res.x_mm, frames[0].table_mm)
    truth = np.interp(xw, x, h)
    assert pse.correlation(detrend(res.height), detrend(truth)) > 0.99
    assert res.height_units == "um" and len(res.marks) >= 15
    t = surf.marks
    idx, ok = sims.match_marks(sim.workpiece_x_mm(res.marks.x_mm, frames[0].table_mm), t.x_mm)
    assert ok.all()   # every mark measured on the moving workpiece is one the knives cut ...
    np.testing.assert_allclose(res.marks.width_mm, t.width_mm[idx], atol=0.05)   # ... its width within 0.05 mm
    np.testing.assert_allclose(res.marks.height_um, t.height_um[idx], rtol=0.10)     # ... its height within 10 %
    sd, _ = rec.albedo_sd(frames[0].image, frames[1].image, frames[2].image, shift, 2 * shift)
    assert sd == pytest.approx(scene.albedo.target_sd, rel=0.06)


def test_stitched_profile_follows_the_workpiece(sims):
    """Successive pairs (frames alternating lights at every trigger) stitched by their encoder
    positions give one continuous profile longer than the field of view."""
    cam, scene, surf, x, h = sims.rig("beech", (60.0,), 100.0, 3000.0, 128, length_mm=140.0)
    sim = cs.CameraSim(scene, cam, seed=8)
    rec = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm), (128, cam.width_px))
    speed = 200.0
    step = cs.trigger_step_counts(speed, cam)
    e0 = int(30.0 / cam.mm_per_count)
    frames = [sim.frame(e0 + k * step, k % 2, speed_mm_s=speed) for k in range(8)]
    stitch = ph.ProfileStitcher(1.0 / cam.px_per_mm)
    offset = exposure_offset_mm(speed, 1e-3, cam.trigger_latency_s)
    for a, b in zip(frames, frames[1:]):
        first, second = (a, b) if a.light_index == 0 else (b, a)  # eq. 4.7 wants light 0 first
        d = (second.encoder_count - first.encoder_count) * cam.px_per_count
        res = rec.pair(first.image, second.image, d, find_marks=False)
        # The encoder's position of image 1 at mid-exposure.
        table = first.encoder_count * cam.mm_per_count + offset
        # Workpiece-fixed coordinate: image x minus table travel (image x runs along -x).
        stitch.add(res.x_mm[0] - table, res.height_ps_um)
    gx, gz = stitch.profile()
    assert gx[-1] - gx[0] > 52.0 + 5 * step * cam.mm_per_count - 1.0
    xw = sim.workpiece_x_mm(gx, 0.0)  # g = image x - table: table 0 maps g to workpiece x
    assert pse.correlation(detrend(gz), detrend(np.interp(xw, x, h))) > 0.99
    assert stitch.gaps == 0
