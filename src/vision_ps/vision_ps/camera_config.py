"""The simulated camera's configuration (thesis Appendices A and E): sensor, lens, exposure, strobe, trigger.

``camera_sim`` renders with it (and re-exports it); ``camera_setup`` checks what a set-up can do.  Pure numpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CameraConfig", "CameraSimError", "APPENDIX_A_FOCAL_PX", "APPENDIX_A_K1", "APPENDIX_A_FOV_MM",
           "THESIS_PX_PER_COUNT"]

APPENDIX_A_FOCAL_PX = (4602.48067, 4606.12577)
APPENDIX_A_K1 = -0.11749
APPENDIX_A_FOV_MM = 52.0  # the 52 mm x 40 mm field of view, along the columns
THESIS_PX_PER_COUNT = 0.2425  # section 4.6.1


class CameraSimError(ValueError):
    """Invalid simulation input: message says what, where and what was expected."""


@dataclass(frozen=True)
class CameraConfig:
    """Camera, lens and trigger.  Defaults: the new camera with Appendix A's lens."""

    width_px: int = 1292
    height_px: int = 964
    focal_px: tuple[float, float] = APPENDIX_A_FOCAL_PX
    principal_px: tuple[float, float] | None = None  # None: sensor centre ((W-1)/2, (H-1)/2)
    dist_coeffs: tuple[float, ...] = (APPENDIX_A_K1, 0.0, 0.0, 0.0, 0.0)  # OpenCV k1 k2 p1 p2 k3
    fov_mm: float = APPENDIX_A_FOV_MM
    px_per_mm_override: float | None = None  # None: width_px / fov_mm
    bits: int = 8  # 8 or 12 (12-bit data in uint16, as the camera's Mono16 mode)
    full_well_e: float = 10000.0
    read_noise_e: float = 10.0
    prnu: float = 0.005  # pixel response non-uniformity (fixed pattern), relative sd
    gain_db: float = 0.0  # manual gain 0-24.4 dB (Appendix E)
    signal_e_per_s: float = 6.0e6  # electrons/s from a flat surface of albedo 1 under one light
    fps: float = 30.0  # Appendix E (full frame; fewer rows read faster: ``camera_setup``)
    exposure_us: float = 1000.0  # shutter open (``frame``'s default exposure)
    strobe_us: float = 0.0  # > 0: the light is a pulse this long inside the exposure; 0: on throughout
    strobe_delay_us: float = 0.0  # pulse start after the shutter opens (the camera's strobe output)
    strobe_overdrive: float = 1.0  # pulse peak light over the continuous light (LED driver overdrive)
    strobe_jitter_s: float = 0.1e-6  # pulse start jitter of the LED driver
    px_per_count: float = THESIS_PX_PER_COUNT
    trigger_latency_s: float = 10e-6  # deterministic hardware trigger (section 4.6.1)
    trigger_jitter_s: float = 1e-6
    oversample: int = 4  # render samples per pixel along the feed

    @property
    def px_per_mm(self) -> float:
        return float(self.px_per_mm_override or self.width_px / self.fov_mm)

    @property
    def mm_per_count(self) -> float:
        return self.px_per_count / self.px_per_mm

    @property
    def principal(self) -> tuple[float, float]:
        if self.principal_px is not None:
            return tuple(map(float, self.principal_px))
        return ((self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)

    @property
    def camera_matrix(self) -> np.ndarray:
        cx, cy = self.principal
        return np.array([[self.focal_px[0], 0.0, cx], [0.0, self.focal_px[1], cy], [0.0, 0.0, 1.0]])

    def light_s(self, exposure_s: float | None = None) -> float:
        """Light collected per frame in seconds of the continuous light (the signal scales with it):
        the strobe pulse times its overdrive, else the exposure."""
        if self.strobe_us:
            return self.strobe_us * 1e-6 * self.strobe_overdrive
        return self.exposure_us * 1e-6 if exposure_s is None else float(exposure_s)

    @property
    def max_dn(self) -> int:
        return (1 << self.bits) - 1

    @property
    def dtype(self):
        return np.uint8 if self.bits <= 8 else np.uint16

    def validate(self) -> "CameraConfig":
        def bad(name, value, expected):
            raise CameraSimError(f"CameraConfig.{name}: got {value!r}; expected {expected}")
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 16):
                bad(name, v, "an integer >= 16")
        if self.bits not in (8, 12, 16):
            bad("bits", self.bits, "8, 12 or 16")
        for name in ("fov_mm", "full_well_e", "signal_e_per_s", "fps", "px_per_count"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, v, "a finite value > 0")
        for name in ("strobe_us", "strobe_delay_us"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                bad(name, v, "a finite value >= 0")
        if not (math.isfinite(self.strobe_overdrive) and self.strobe_overdrive >= 1.0):
            bad("strobe_overdrive", self.strobe_overdrive, "a finite value >= 1")
        if not (math.isfinite(self.exposure_us) and 0 < self.exposure_us <= 1e6):
            bad("exposure_us", self.exposure_us, "0 < t <= 1e6 us")
        if self.strobe_us and self.strobe_delay_us + self.strobe_us > self.exposure_us:
            bad("strobe_us", self.strobe_us, f"a pulse inside the {self.exposure_us:g} us exposure (delay "
                f"{self.strobe_delay_us:g} us + pulse <= exposure)")
        if not (isinstance(self.oversample, int) and 1 <= self.oversample <= 16):
            bad("oversample", self.oversample, "an integer in 1..16")
        return self
