"""Albedo of the species textures (section 4.5, Table 4.1) measured through the camera."""
import numpy as np
import pytest
from scipy.stats import spearmanr

from vision_ps import albedo
from vision_ps import camera_sim as cs
from vision_ps import photometric as ph

pytestmark = pytest.mark.unit

P_VIEW = 40.0  # table position of the static sample [mm]


def _table_4_1(thesis):
    rows = thesis["table_4_1_albedo"]["rows"]
    return [(sp, w, sd, c) for sp, w, sd, c in rows]


def _static_triplet(sims, species, width_mm, sd, seed=1, rows=256):
    cam, scene, *_ = sims.rig(species, (60.0,), width_mm * 50.0, 3000.0, rows, albedo_sd=sd, seed=seed)
    sim = cs.CameraSim(scene, cam, seed=seed + 10)
    frames = [sim.frame(0, k, table_mm=P_VIEW).image for k in range(3)]
    rec = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm), frames[0].shape)
    return rec, frames


@pytest.mark.scenario
def test_scaled_albedo_spread_matches_table_4_1(sims, thesis):
    """Three static images (lights at 80 deg, azimuths 0/180/150), eq. 4.4, section 4.5 scaling:
    the measured spread equals the sample's Table 4.1 value (the texture is calibrated to it;
    the test checks the whole chain: rendering, noise, 8-bit ADC, eq. 4.4, max scaling)."""
    measured = []
    for species, width, sd, _ in _table_4_1(thesis):
        if sd >= 0.5:
            continue  # ramin sample 4: impossible, see the next test
        rec, (f1, f2, f3) = _static_triplet(sims, species, width, sd)
        got, eta = rec.albedo_sd(f1, f2, f3)
        measured.append((species, sd, got))
        assert eta.shape == f1.shape
        assert got == pytest.approx(sd, rel=0.05), (species, sd, got)
    assert len(measured) == 7


def test_table_4_1_ramin_sample_4_is_out_of_bounds(thesis):
    """0.5234 cannot be the SD of data scaled into [0, 1] (at most 0.5): refused with a reason."""
    sd = max(r[2] for r in _table_4_1(thesis))
    assert sd > 0.5
    with pytest.raises(albedo.AlbedoError, match="at most 0.5"):
        albedo.make_albedo("ramin", (0, 10), (0, 10), 0.04, target_sd=sd)


def test_unreachable_spread_for_a_texture_is_refused():
    flat = albedo.SPECIES["beech"]
    import dataclasses
    weak = dataclasses.replace(flat, band_weight=0.05, pore_weight=0.0, fleck_weight=0.0,
                               speckle_weight=0.05)
    with pytest.raises(albedo.AlbedoError, match="reaches at most"):
        albedo.make_albedo(weak, (0, 20), (0, 10), 0.04, target_sd=0.45)


def test_albedo_field_is_deterministic_and_seeded():
    a = albedo.make_albedo("oak", (0, 10), (0, 5), 0.04, seed=3)
    b = albedo.make_albedo("oak", (0, 10), (0, 5), 0.04, seed=3)
    c = albedo.make_albedo("oak", (0, 10), (0, 5), 0.04, seed=4)
    assert np.array_equal(a.values, b.values) and not np.array_equal(a.values, c.values)
    assert a.values.max() == pytest.approx(albedo.SPECIES["oak"].base_albedo, rel=1e-6)
    assert albedo.scaled_sd(a.values) == pytest.approx(albedo.SPECIES["oak"].default_sd, rel=1e-3)


@pytest.mark.scenario
def test_ps_sfs_correlation_falls_as_albedo_spread_rises(sims, thesis):
    """Table 4.1's finding: SFS assumes a uniform albedo, so its profile departs from the PS
    profile more as the albedo spread grows.  (1) One texture at rising contrast: strictly
    falling.  (2) Table 4.1's samples: the low-spread ones (beech, < 0.15) keep SFS far closer to
    PS than the high-spread ones (> 0.3: ramin, oak); single samples scatter (as the thesis'
    spruce and oak do), so groups are compared, each sample averaged over two views."""
    sweep = []
    for sd in (0.03, 0.1, 0.2, 0.3):
        rec, (f1, f2, _) = _static_triplet(sims, "oak", 2.0, sd, seed=7, rows=512)
        sweep.append(rec.ps_sfs_correlation(f1, f2))
    assert all(a > b for a, b in zip(sweep, sweep[1:])), sweep
    assert sweep[0] > 0.9
    pairs = []
    for species, width, sd, _ in _table_4_1(thesis):
        if sd >= 0.5:
            continue
        cam, scene, *_ = sims.rig(species, (60.0,), width * 50.0, 3000.0, 512, albedo_sd=sd)
        sim = cs.CameraSim(scene, cam, seed=3)
        rec = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm), (512, cam.width_px))
        corr = [rec.ps_sfs_correlation(sim.frame(0, 0, table_mm=p).image,
                                       sim.frame(0, 1, table_mm=p).image) for p in (35.0, 75.0)]
        pairs.append((sd, float(np.mean(corr))))
    low = np.mean([c for sd, c in pairs if sd < 0.15])
    high = np.mean([c for sd, c in pairs if sd > 0.3])
    assert low > 0.85 and low - high > 0.1, pairs
    rho, _ = spearmanr([p[0] for p in pairs], [p[1] for p in pairs])
    assert rho < 0, pairs
