"""Specular highlights: masked out of the reconstruction, reported, refused only beyond the limits."""
import json

import cv2
import numpy as np
import pytest

from vision_ps import camera_sim as cs
from vision_ps import highlights as hl
from vision_ps import photometric as ph
from vision_ps import ps_equations as pse
from vision_ps import saturation as sat
from vision_ps.integration import detrend
from vision_ps.pair_pipeline import Frame, PairPipeline, PipelineConfig
from vision_ps.ps_cli import main

pytestmark = pytest.mark.unit

SPEED = 50.0
TRUE_WIDTH_MM = 2.0       # 200 mm/s, 3000 rpm, 2 knives (the oak sample of test_vision_cli)


@pytest.fixture(scope="module")
def rig(sims):
    """Oak at 50 mm/s (the chapter-4 conveyor), 256 rows, two frames under lights 0 and 180 deg, and a
    pool of glossy facets on the workpiece."""
    cam, scene, surf, x, h = sims.rig("oak", (60.0, 60.003), 200.0, 3000.0, 256, seed=4)
    sim = cs.CameraSim(scene, cam, seed=4)
    step = cs.trigger_step_counts(SPEED, cam)
    e1 = int(35 / cam.mm_per_count)
    shots = [sim.frame(e1 + k * step, k % 2, speed_mm_s=SPEED) for k in range(4)]
    half_mm = (cam.height_px / 2 + 8) / cam.px_per_mm
    facets = hl.glossy_facets(scene.x_range_mm, half_mm, sim.lights.zenith_deg, sim.lights.azimuths_deg,
                              density_per_mm2=20.0, seed=7)
    cfg = ph.PSConfig(px_per_mm=cam.px_per_mm, radius_mm=60.0, cut_feed_mm_s=200.0, rpm=3000.0)
    return dict(cam=cam, sim=sim, shots=shots, step=step, shift=step * cam.px_per_count, facets=facets,
                cfg=cfg, surf=surf, x=x, h=h)


@pytest.fixture(scope="module")
def highlighted(rig):
    cache = {}

    def get(fraction):
        if fraction not in cache:
            cache[fraction] = hl.highlight_frames(rig["sim"], rig["shots"][:2], rig["facets"], fraction)[0]
        return cache[fraction]
    return get


def _correlation(rig, res, table_mm):
    """Correlation (eq. 4.13) of the reconstructed profile with the truth it saw, as test_vision_cli."""
    true_h = np.interp(rig["sim"].workpiece_x_mm(res.x_mm, table_mm), rig["x"], rig["h"])
    return pse.correlation(detrend(res.height), detrend(true_h))


def test_highlight_model_clips_the_chosen_fraction_under_one_light_only(rig, highlighted):
    f1, f2 = highlighted(0.03)
    full = rig["cam"].max_dn
    for f, clean in zip((f1, f2), rig["shots"]):
        assert np.mean(f.image >= full) == pytest.approx(0.03, abs=0.004)
        assert np.all(f.image >= clean.image)                       # highlights only add light
    # A facet turned to light 0 is dark under light 1 (opposite azimuths): the clipped spots differ.
    same = (f1.image >= full)[:, :-64] & (f2.image >= full)[:, int(round(rig["shift"])):][:, :f1.image.shape[1] - 64]
    assert same.mean() < 0.1 * 0.03
    lobe = hl.lobe(np.array([hl.half_vector(80.0, 0.0)]), 80.0, 180.0)
    assert lobe[0] < 1e-6
    assert hl.peak_ratio(80.0) == pytest.approx(0.05 * 13.5 * np.cos(np.radians(40)) / (0.5 * np.cos(np.radians(80))))


@pytest.mark.parametrize("fraction", [0.01, 0.03, 0.05])
def test_pair_with_highlights_reconstructs(rig, highlighted, fraction):
    """1-5 % of the pixels clipped: correlation >= 0.97 with the truth and the mark widths right;
    without the mask the same pair is far off (the highlights matter)."""
    f1, f2 = highlighted(fraction)
    rec = ph.Reconstructor(rig["cfg"], f1.image.shape)
    clean = rec.pair(rig["shots"][0].image, rig["shots"][1].image, rig["shift"])
    res = rec.pair(f1.image, f2.image, rig["shift"])
    corr = _correlation(rig, res, f1.table_mm)
    assert corr >= 0.97, corr
    assert res.saturated_fraction == pytest.approx((fraction, fraction), abs=0.004)
    assert len(res.marks) == len(clean.marks)
    assert np.mean(res.marks.width_mm) == pytest.approx(TRUE_WIDTH_MM, abs=0.02)
    np.testing.assert_allclose(res.marks.width_mm, clean.marks.width_mm, atol=0.05)
    assert res.width_sd_mm == pytest.approx(np.std(rig["surf"].marks.width_mm), abs=0.03)
    unmasked = rec.pair(f1.image, f2.image, rig["shift"], full_dn=None)
    assert _correlation(rig, unmasked, f1.table_mm) < 0.9


def test_refusal_threshold_on_the_highlight_coverage(rig, highlighted):
    """Refused when the pair's highlights cover more than half of it (MAX_MASKED_FRACTION): 12 %
    clipped is refused with the numbers; a pair just below the limit is accepted."""
    rec = ph.Reconstructor(rig["cfg"], rig["shots"][0].image.shape)
    f1, f2 = highlighted(0.12)
    rep = rec.highlight_report(f1.image, f2.image, rig["shift"])
    assert rep.masked_fraction > sat.MAX_MASKED_FRACTION and not rep.usable
    with pytest.raises(sat.HighlightError) as err:
        rec.pair(f1.image, f2.image, rig["shift"])
    msg = str(err.value)
    assert "highlights cover" in msg and "expected at most 50 %" in msg and "pair with D" in msg
    assert "\n" not in msg
    g1, g2 = highlighted(0.08)
    m = rec.highlight_report(g1.image, g2.image, rig["shift"]).masked_fraction
    assert 0.4 < m < sat.MAX_MASKED_FRACTION
    res = rec.pair(g1.image, g2.image, rig["shift"])
    assert _correlation(rig, res, g1.table_mm) >= 0.97
    assert np.mean(res.marks.width_mm) == pytest.approx(TRUE_WIDTH_MM, abs=0.02)
    # the same pair against a limit just below / just above its coverage
    tight = ph.Reconstructor(rig["cfg"], g1.image.shape, max_masked_fraction=m - 0.005)
    with pytest.raises(sat.HighlightError):
        tight.pair(g1.image, g2.image, rig["shift"])
    ph.Reconstructor(rig["cfg"], g1.image.shape, max_masked_fraction=m + 0.005).pair(g1.image, g2.image, rig["shift"])


def _clipped_streak(rig, centre_col, columns):
    img = rig["shots"][0].image.copy()
    c0 = int(round(centre_col - columns / 2))
    img[:, c0:c0 + columns] = rig["cam"].max_dn
    return img


def test_refusal_threshold_on_untrusted_columns(rig):
    """A streak clipped across all rows leaves its columns (dilated by 2 px) no row: 44 columns (3.4 %
    of 1292) exceed MAX_UNTRUSTED_COLUMN_FRACTION and are refused."""
    img1 = _clipped_streak(rig, 700, 40)
    rec = ph.Reconstructor(rig["cfg"], img1.shape)
    with pytest.raises(sat.HighlightError, match=r"of the columns keep fewer than 25 %.*expected at most 2 %"):
        rec.pair(img1, rig["shots"][1].image, rig["shift"])


def test_untrusted_columns_below_the_threshold_are_filled_along_x(rig):
    """20 clipped columns (24 with the dilation, 1.9 %): accepted and filled along x.  Inside a mark the
    gradient of a circular arc is linear in x and the fill is exact; over a cusp it moves the cusp and
    leaves a height step (the integral over the gap is unknown): the marks away from it stay right."""
    s1, s2 = rig["shots"][:2]
    rec = ph.Reconstructor(rig["cfg"], s1.image.shape)
    clean = rec.pair(s1.image, s2.image, rig["shift"])
    ppm = rig["cam"].px_per_mm
    mid = len(clean.marks) // 2
    inside = rec.pair(_clipped_streak(rig, clean.marks.vertex_mm[mid] * ppm, 20), s2.image, rig["shift"])
    assert inside.filled_fraction == pytest.approx(24 / inside.x_mm.size, abs=0.002)
    assert _correlation(rig, inside, s1.table_mm) >= 0.97
    np.testing.assert_allclose(inside.marks.width_mm, clean.marks.width_mm, atol=0.05)
    cusp_mm = clean.marks.right_mm[mid]
    over = rec.pair(_clipped_streak(rig, cusp_mm * ppm, 20), s2.image, rig["shift"])
    far = [k for k in range(len(clean.marks)) if min(abs(clean.marks.left_mm[k] - cusp_mm),
                                                         abs(clean.marks.right_mm[k] - cusp_mm)) > 1.0]
    got = {round(float(x), 1): w for x, w in zip(over.marks.vertex_mm, over.marks.width_mm)}
    for k in far:
        w = got.get(round(float(clean.marks.vertex_mm[k]), 1))
        assert w is not None and w == pytest.approx(clean.marks.width_mm[k], abs=0.05), k


def test_planer_ps_masks_reports_and_refuses(rig, highlighted, tmp_path, capsys):
    f1, f2 = highlighted(0.03)
    paths = []
    for k, f in enumerate((f1, f2)):
        p = tmp_path / f"h{k + 1}.png"
        cv2.imwrite(str(p), f.image)
        paths.append(str(p))
    csv = tmp_path / "h.csv"
    base = ["--image1", paths[0], "--image2", paths[1], "--px-per-mm", str(rig["cam"].px_per_mm),
            "--shift-counts", str(rig["step"])]
    code = main(base + ["--radius-mm", "60", "--json", "--csv", str(csv)])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    assert d["saturated_fraction"] == pytest.approx([0.03, 0.03], abs=0.004)
    assert 0.0 <= d["filled_fraction"] < 0.02
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    true_h = np.interp(rig["sim"].workpiece_x_mm(data[:, 0], f1.table_mm), rig["x"], rig["h"])
    assert pse.correlation(detrend(data[:, 1]), detrend(true_h)) >= 0.97
    assert np.mean([m["width_mm"] for m in d["marks"]]) == pytest.approx(TRUE_WIDTH_MM, abs=0.02)
    code = main(base)
    out, err = capsys.readouterr()
    assert code == 0 and "highlights: " in out and "masked out" in out
    # the limits are flags: a stricter coverage limit refuses the same pair, on one line
    code = main(base + ["--max-highlight-fraction", "0.05"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "highlights cover" in err and "expected at most 5 %" in err
    code = main(base + ["--max-highlight-fraction", "2"])
    out, err = capsys.readouterr()
    assert code == 2 and "expected a fraction 0..1" in err


def test_pipeline_reports_saturation_and_skips_refused_pairs(rig):
    sim, cam = rig["sim"], rig["cam"]
    frames, _ = hl.highlight_frames(sim, rig["shots"], rig["facets"], 0.03)
    pipe = PairPipeline(PipelineConfig(px_per_count=cam.px_per_count, width_px=cam.width_px,
                                       height_px=cam.height_px, bits=cam.bits, profile_every_pairs=3))
    out = []
    for k, f in enumerate(frames):
        out += pipe.add_frame(Frame(f.image, k, f.light_index, f.encoder_count, f.px_per_mm, f.exposure_s))
    out.append(pipe.flush())
    assert pipe.pairs == 3 and pipe.skipped["saturated"] == 0
    assert pipe.saturated_fraction == pytest.approx(np.mean(frames[-1].image >= cam.max_dn))
    assert pipe.saturated_fraction_max >= pipe.saturated_fraction > 0.02
    assert pipe.counters()["saturated_frames"] == 4
    sp = next(p for p in out if p is not None)
    assert sp.saturated_fraction == pytest.approx(max(np.mean(f.image >= cam.max_dn) for f in frames))
    pm = pipe.measure_pair(*(Frame(f.image, k, f.light_index, f.encoder_count, f.px_per_mm, f.exposure_s)
                             for k, f in enumerate(frames[:2])), cam.px_per_count, SPEED)
    assert pm.saturated_fraction == pytest.approx(max(np.mean(f.image >= cam.max_dn) for f in frames[:2]))
    # a pair beyond the coverage limit: skipped as saturated, with the reason
    bad, _ = hl.highlight_frames(sim, rig["shots"][:2], rig["facets"], 0.12)
    pipe2 = PairPipeline(PipelineConfig(px_per_count=cam.px_per_count, width_px=cam.width_px,
                                        height_px=cam.height_px, bits=cam.bits))
    for k, f in enumerate(bad):
        pipe2.add_frame(Frame(f.image, k, f.light_index, f.encoder_count, f.px_per_mm, f.exposure_s))
    assert pipe2.pairs == 0 and pipe2.skipped["saturated"] == 1
    assert "saturated: pair with D" in pipe2.last_skip and "highlights cover" in pipe2.last_skip


def test_12_bit_frames_clip_at_4095_in_the_pipeline(sims):
    """Mono16 frames holding 12-bit data: full scale is 2^bits - 1 (PipelineConfig.bits), not 65535."""
    cam, scene, surf, x, h = sims.rig("beech", (60.0,), 100.0, 3000.0, 128, bits=12, seed=5)
    sim = cs.CameraSim(scene, cam, seed=5)
    step = cs.trigger_step_counts(SPEED, cam)
    e1 = int(35 / cam.mm_per_count)
    shots = [sim.frame(e1 + k * step, k, speed_mm_s=SPEED) for k in range(2)]
    facets = hl.glossy_facets(scene.x_range_mm, (cam.height_px / 2 + 8) / cam.px_per_mm, 80.0, (0.0, 180.0),
                              density_per_mm2=20.0, seed=3)
    frames, _ = hl.highlight_frames(sim, shots, facets, 0.03)
    assert frames[0].image.dtype == np.uint16 and frames[0].image.max() == 4095
    pipe = PairPipeline(PipelineConfig(width_px=cam.width_px, height_px=cam.height_px, bits=12))
    pm = pipe.measure_pair(*(Frame(f.image, k, f.light_index, f.encoder_count, f.px_per_mm, f.exposure_s)
                             for k, f in enumerate(frames)), cam.px_per_count, SPEED, radius_mm=60.0)
    assert pm.saturated_fraction == pytest.approx(0.03, abs=0.005)
    true_h = np.interp(sim.workpiece_x_mm(pm.result.x_mm, frames[0].table_mm), x, h)
    assert pse.correlation(detrend(pm.result.height), detrend(true_h)) >= 0.97
    assert np.mean(pm.result.marks.width_mm) == pytest.approx(2.0, abs=0.02)
    rec = pipe.reconstructor(cam.px_per_mm)
    dtype_scale = rec.pair(frames[0].image, frames[1].image, step * cam.px_per_count, full_dn="dtype")
    assert dtype_scale.saturated_fraction == (0.0, 0.0)          # 65535 never reached: nothing masked
    unmasked_h = np.interp(sim.workpiece_x_mm(dtype_scale.x_mm, frames[0].table_mm), x, h)
    assert pse.correlation(detrend(dtype_scale.height_ps_um), detrend(unmasked_h)) < 0.8
