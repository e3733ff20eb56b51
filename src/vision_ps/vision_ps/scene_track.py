"""A growing camera scene for a long workpiece cut a block at a time (the ``dps_camera`` node's sim source).

Successive ground-truth profiles are stitched by their start position onto one grid; albedo and
roughness come in fixed workpiece chunks made once each (``camera_sim.make_scene``, seeded by the
chunk index), so both frames of a photometric pair see the same wood.  Pure numpy, no ROS.
"""
from __future__ import annotations

import math

import numpy as np

from . import albedo as albedo_mod
from .camera_sim import CameraConfig, CameraSimError, LightConfig, Scene, make_scene

__all__ = ["SceneTrack"]


class SceneTrack:
    """A scene that grows with successive ground-truth profiles (a long workpiece, cut a block at
    a time) and forgets what has passed the camera.

    Profiles are stitched by their start position (workpiece x) onto one uniform grid; each new
    block is offset to meet the track where they overlap (every block's heights are above its
    own deepest point).  The albedo and roughness come in fixed workpiece chunks, each made once
    (``make_scene`` on that stretch, seeded by its index), so a workpiece point keeps its albedo
    however often the scene is rebuilt: both frames of a photometric pair see the same wood.
    """

    def __init__(self, camera: CameraConfig, *, lights: LightConfig | None = None,
                 species="beech", exposure_s: float = 1e-3, gain_db: float | None = None,
                 roughness_um: float = 0.2, chunk_mm: float = 100.0, seed: int = 0):
        self.camera = camera.validate()
        self.lights = lights or LightConfig()
        albedo_mod.species_texture(species)  # fail early on an unknown species
        self.species = species
        self.exposure_s = float(exposure_s)
        self.gain_db = gain_db
        self.roughness_um = float(roughness_um)
        self.seed = int(seed)
        pix = 1.0 / self.camera.px_per_mm
        self._chunk_cols = max(16, int(round(chunk_mm / pix)))
        self._chunk_mm = self._chunk_cols * pix
        self._anchor = None  # workpiece x of chunk 0's first column
        self._chunks = {}  # index -> (albedo values, roughness or None, AlbedoField of the chunk)
        self._x0 = None
        self._dx = None
        self._h = np.zeros(0)
        self._scene = None
        self.resets = 0  # profiles that could not be joined to the track (gap or jump back)

    @property
    def scene(self) -> Scene | None:
        """The scene last built by ``scene_for`` (None after a reset)."""
        return self._scene

    @property
    def coverage_mm(self) -> tuple[float, float] | None:
        """(first, last) workpiece x of the stitched ground truth, None before any profile."""
        if self._x0 is None or self._h.size < 2:
            return None
        return self._x0, self._x0 + self._dx * (self._h.size - 1)

    def add_profile(self, start_mm: float, spacing_mm: float, heights_um) -> None:
        h = np.asarray(heights_um, np.float64)
        if h.ndim != 1 or h.size < 2 or not np.all(np.isfinite(h)):
            raise CameraSimError(f"ground-truth profile: got {h.size} heights; expected at least "
                                 "2 finite values")
        if not (math.isfinite(spacing_mm) and spacing_mm > 0 and math.isfinite(start_mm)):
            raise CameraSimError(f"ground-truth profile: start {start_mm!r}, spacing {spacing_mm!r}; "
                                 "expected finite values and a spacing > 0 mm")
        xs = float(start_mm) + float(spacing_mm) * np.arange(h.size)
        cov = self.coverage_mm
        tol = 1.5 * self._dx if self._dx else 0.0
        if cov is not None and xs[0] >= cov[0] - tol and xs[-1] <= cov[1]:
            return  # nothing new
        if cov is None or xs[0] > cov[1] + tol or xs[0] < cov[0] - tol:  # first, gap, or a new run
            if cov is not None:
                self.resets += 1
            self._x0, self._dx, self._h = float(xs[0]), float(spacing_mm), h.copy()
            self._scene = None
            if self._anchor is None:
                self._anchor = float(xs[0])
            return
        grid = self._x0 + self._dx * np.arange(self._h.size)
        common = grid >= xs[0]
        offset = float(np.mean(self._h[common] - np.interp(grid[common], xs, h))) if common.any() else \
            float(self._h[-1] - h[0])
        # the grid point within half a sample of the block's end is covered (flooring lost it when a
        # block's grid sat a hair before the track's, and the next block then looked like a gap)
        n_new = int(math.floor((xs[-1] - self._x0) / self._dx + 0.5)) + 1
        new_x = self._x0 + self._dx * np.arange(self._h.size, n_new)
        self._h = np.concatenate((self._h, np.interp(new_x, xs, h) + offset))

    def forget_before(self, x_mm: float) -> None:
        """Drop ground truth and albedo chunks entirely before workpiece x ``x_mm``."""
        if self._x0 is not None:
            k = int(math.floor((x_mm - self._x0) / self._dx))
            if 0 < k < self._h.size - 2:
                self._h = self._h[k:]
                self._x0 += k * self._dx
        if self._anchor is not None:
            first = int(math.floor((x_mm - self._anchor) / self._chunk_mm))
            for i in [i for i in self._chunks if i < first]:
                del self._chunks[i]

    def _chunk(self, i: int):
        if i not in self._chunks:
            u0 = self._anchor + i * self._chunk_mm
            sc = make_scene(np.array([u0, u0 + self._chunk_mm]), np.zeros(2), camera=self.camera,
                            species=self.species, lights=self.lights, exposure_s=self.exposure_s,
                            gain_db=self.gain_db, roughness_um=self.roughness_um,
                            seed=self.seed * 7919 + (i % (1 << 20)))
            n = self._chunk_cols
            rough = None if sc.roughness_um is None else sc.roughness_um[:, :n]
            self._chunks[i] = (sc.albedo.values[:, :n], rough, sc.albedo)
        return self._chunks[i]

    def scene_for(self, lo_mm: float, hi_mm: float) -> Scene | None:
        """A scene covering workpiece x [lo, hi] (the last one if it still does), or None if the
        ground truth does not cover it yet."""
        cov = self.coverage_mm
        if cov is None or lo_mm < cov[0] or hi_mm > cov[1]:
            return None
        sc = self._scene
        if sc is not None and sc.x_range_mm[0] <= lo_mm and hi_mm <= sc.x_range_mm[1]:
            return sc
        span = hi_mm - lo_mm
        a = max(cov[0], lo_mm - 0.5)
        b = min(cov[1], hi_mm + 2.0 * span)  # room for the next frames
        pix = 1.0 / self.camera.px_per_mm
        pad = 8 * pix
        i0 = int(math.floor((a - pad - self._anchor) / self._chunk_mm))
        i1 = int(math.floor((b + pad - self._anchor) / self._chunk_mm))
        parts = [self._chunk(i) for i in range(i0, i1 + 1)]
        values = np.concatenate([p[0] for p in parts], axis=1)
        rough = None if parts[0][1] is None else np.concatenate([p[1] for p in parts], axis=1)
        u0 = self._anchor + i0 * self._chunk_mm
        k0 = max(0, int(math.floor((a - pad - u0) / pix)))
        k1 = min(values.shape[1], int(math.ceil((b + pad - u0) / pix)) + 1)
        ref = parts[0][2]
        field_ = albedo_mod.AlbedoField(u0 + k0 * pix, pix, ref.w0_mm, ref.dw_mm,
                                        np.ascontiguousarray(values[:, k0:k1]), ref.species,
                                        ref.contrast, ref.target_sd)
        rough = None if rough is None else np.ascontiguousarray(rough[:, k0:k1])
        dx = pix / self.camera.oversample
        a = self._anchor + dx * math.ceil((a - self._anchor) / dx - 1e-9)  # one fine grid for all scenes
        xf = a + dx * np.arange(int(math.floor((b - a) / dx + 1e-9)) + 1)
        grid = self._x0 + self._dx * np.arange(self._h.size)
        self._scene = Scene(float(xf[0]), dx, np.interp(xf, grid, self._h), field_, rough)
        return self._scene
