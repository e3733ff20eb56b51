"""Shared simulation factories for the vision_ps tests (cached: scenes cost ~0.3-1 s)."""
import functools
import math

import numpy as np
import pytest

from planer_tools.thesis_reference import load_tables
from plant_sim.ecat import CuttingParams, resample_uniform, simulate_surface
from vision_ps import camera_sim as cs
from vision_ps import photometric as ph
from vision_ps import ps_equations as pse
from vision_ps.registration import exposure_offset_mm


@pytest.fixture(scope="session")
def thesis():
    """The transcribed thesis tables (targets the tests compare with, never code inputs)."""
    return load_tables()


@functools.lru_cache(maxsize=None)
def ecat_profile(radii=(60.0,), feed=100.0, rpm=3000.0, length_mm=110.0, vib_um=0.0,
                 per_rev=1.0, knife_angles=None):
    """ECAT surface about ``length_mm`` long: (surface, x_mm, height_um) at 5 um spacing."""
    params = CuttingParams(tuple(radii), feed, rpm, vib_um, per_rev)
    rev_mm = feed / (rpm / 60.0)
    surf = simulate_surface(params, revs=int(math.ceil(length_mm / rev_mm)),
                            knife_angles_rad=knife_angles)
    x, h = resample_uniform(surf, 0.005)
    return surf, x, h


@functools.lru_cache(maxsize=None)
def rig(species="beech", radii=(60.0,), feed=100.0, rpm=3000.0, rows=256, width=1292,
        exposure_s=1e-3, gain_db=0.0, albedo_sd=None, diffuse_fraction=0.0, vib_um=0.0,
        per_rev=1.0, bits=8, seed=1, fov_mm=52.0, length_mm=110.0):
    """(camera config, scene, surface, x, h) for a species sample cut with the given knives."""
    surf, x, h = ecat_profile(radii, feed, rpm, length_mm, vib_um, per_rev)
    cam = cs.CameraConfig(width_px=width, height_px=rows, bits=bits, fov_mm=fov_mm)
    scene = cs.make_scene(x, h, camera=cam, species=species, albedo_sd=albedo_sd,
                          exposure_s=exposure_s, gain_db=gain_db,
                          diffuse_fraction=diffuse_fraction, seed=seed)
    return cam, scene, surf, x, h


def dynamic_vs_static(species, radii, feed, rpm, speed_mm_s, exposure_s, gain_db=0.0,
                      slip_sd_fraction=0.0, encoder_scale_error=0.001, rows=256, seed=2,
                      albedo_sd=None, slip_fraction=0.0):
    """Section 4.7's comparison, simulated.

    Static: the sample at rest where the encoder reads e1, frames under lights 0 and 1, PS.
    Dynamic: the sample moving at ``speed_mm_s``; frames triggered at e1 and at the first count
    one frame period later (30 fps), matched by the encoder shift (eq. 4.14-4.15) with the
    nominal 0.2425 px/count while the true travel differs by the encoder calibration error and
    belt slip.  Both profiles are placed by the encoder (dynamic frames include the travel to
    mid-exposure, ``exposure_offset_mm``) and correlated (eq. 4.13) where they overlap.
    Returns (correlation, encoder shift D, true shift).
    """
    cam, scene, *_ = rig(species, radii, feed, rpm, rows, 1292, exposure_s, gain_db, albedo_sd)
    motion = cs.MotionConfig(slip_fraction=slip_fraction, slip_sd_fraction=slip_sd_fraction,
                             encoder_scale_error=encoder_scale_error)
    sim = cs.CameraSim(scene, cam, motion=motion, seed=seed)
    e1 = int(35.0 / cam.mm_per_count)
    p_static = sim.table_mm_for_count(e1)  # at rest, encoder at e1
    s1 = sim.frame(e1, 0, table_mm=p_static, exposure_s=exposure_s, gain_db=gain_db)
    s2 = sim.frame(e1, 1, table_mm=p_static, exposure_s=exposure_s, gain_db=gain_db)
    step = cs.trigger_step_counts(speed_mm_s, cam)
    d1 = sim.frame(e1, 0, speed_mm_s=speed_mm_s, exposure_s=exposure_s, gain_db=gain_db)
    d2 = sim.frame(e1 + step, 1, speed_mm_s=speed_mm_s, exposure_s=exposure_s, gain_db=gain_db)
    rec = ph.Reconstructor(ph.PSConfig(px_per_mm=cam.px_per_mm), (rows, cam.width_px))
    shift = step * cam.px_per_count  # eq. 4.14-4.15
    static = rec.pair(s1.image, s2.image, 0.0, find_marks=False)
    dyn = rec.pair(d1.image, d2.image, shift, find_marks=False)
    # Dynamic column j saw the workpiece point that the static frame saw at j - offset.
    off_px = exposure_offset_mm(speed_mm_s, exposure_s, cam.trigger_latency_s) * cam.px_per_mm
    xs = dyn.x_mm * cam.px_per_mm - off_px
    keep = (xs >= 0) & (xs <= static.x_mm[-1] * cam.px_per_mm)
    a = np.interp(xs[keep], static.x_mm * cam.px_per_mm, static.height_ps_um)
    b = dyn.height_ps_um[keep]
    from vision_ps.integration import detrend
    true_shift = (d2.table_mm - d1.table_mm) * cam.px_per_mm
    return pse.correlation(detrend(a), detrend(b)), shift, true_shift


def match_marks(measured_x, truth_x, tol=0.3):
    """For each measured mark, the nearest ground-truth mark (index) and whether it is within tol mm."""
    idx = np.array([int(np.argmin(np.abs(truth_x - x))) for x in measured_x])
    return idx, np.abs(truth_x[idx] - measured_x) < tol


@pytest.fixture(scope="session")
def sims():
    """The factories above, as a fixture (tests run under --import-mode=importlib too)."""
    import types
    return types.SimpleNamespace(ecat_profile=ecat_profile, rig=rig,
                                 dynamic_vs_static=dynamic_vs_static, match_marks=match_marks)
