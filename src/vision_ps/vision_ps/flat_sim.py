"""Flats in the simulator: frames of a flat, uniform, matte white target through ``camera_sim``, averaged by
``flat_field.calibrate`` as a rig's would be.

The target frames come from the same simulated camera as the pairs (its PRNU: the same seed), on their own
noise stream, static (a target on the table), with the pairs' light, exposure and gain.  Used by
``sample_frames``, ``near_light_study`` and the graph's set-up (``planer_bringup``).  Pure numpy, no ROS.
"""
from __future__ import annotations

import math

import numpy as np

from . import camera_sim as cs
from .albedo import AlbedoField
from .flat_field import Flat, calibrate
from .near_light import format_positions

__all__ = ["TARGET_ALBEDO", "target_scene", "target_frames", "simulated_flats"]

TARGET_ALBEDO = 0.9   # a matte white target (a reflectance standard is 0.95-0.99; white paper 0.8-0.9)


def target_scene(camera: cs.CameraConfig, albedo: float = TARGET_ALBEDO, margin_mm: float = 20.0) -> cs.Scene:
    """A flat target of uniform albedo covering the field (and the distortion's reach) with a margin."""
    pix = 1.0 / camera.px_per_mm
    half_x = 0.6 * camera.width_px * pix + margin_mm
    half_w = 0.6 * camera.height_px * pix + margin_mm
    nu, nw = int(math.ceil(2 * half_x / pix)) + 1, int(math.ceil(2 * half_w / pix)) + 1
    field = AlbedoField(-half_x, pix, -half_w, pix, np.full((nw, nu), albedo, np.float32), "target", 0.0, 0.0)
    dx = pix / camera.oversample
    n = int(math.floor(2 * half_x / dx)) + 1
    return cs.Scene(-half_x, dx, np.zeros(n), field, None)


def target_frames(camera: cs.CameraConfig, lights: cs.LightConfig, light_index: int, frames: int, *,
                  exposure_s: float, gain_db: float | None, camera_seed: int, noise_seed: int = 0) -> list:
    """``frames`` target frames under ``light_index``; ``camera_seed``: the seed of the ``CameraSim`` that takes the
    pairs (its PRNU, the sensor's fixed pattern), ``noise_seed``: the target frames' own noise."""
    sim = cs.CameraSim(target_scene(camera), camera, lights, seed=camera_seed)
    sim.rng = np.random.default_rng([int(camera_seed), 104729, int(noise_seed), int(light_index)])
    return [sim.frame(0, light_index, exposure_s=exposure_s, gain_db=gain_db, table_mm=0.0).image
            for _ in range(int(frames))]


def simulated_flats(camera: cs.CameraConfig, lights: cs.LightConfig, *, exposure_s: float, gain_db: float | None,
                    camera_seed: int, frames: int = 16, noise_seed: int = 0, light_indices=(0, 1)) -> list[Flat]:
    """One flat per light of ``light_indices`` (mean of ``frames`` target frames each)."""
    cam = camera.validate()
    lit_s = cam.strobe_us * 1e-6 if cam.strobe_us else float(exposure_s)   # what a frame reports (SimFrame)
    out = []
    for k in light_indices:
        imgs = target_frames(cam, lights, k, frames, exposure_s=exposure_s, gain_db=gain_db, camera_seed=camera_seed,
                             noise_seed=noise_seed)
        out.append(calibrate(imgs, k, lit_s, math.nan if gain_db is None else float(gain_db),
                             format_positions(lights.positions_mm), where=f"simulated target, light {k}"))
    return out
