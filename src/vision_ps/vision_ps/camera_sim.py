"""Camera simulation for dynamic photometric stereo (thesis chapter 4, Appendices A and E).

Frames of the planed surface moving under the camera, lit by one light at a time (Lambert, eq. 4.1;
collimated, or at a position: direction per pixel, 1/r^2 and an LED's fall-off, ``near_light``), as
the new camera (Guppy PRO F-125, Sony ICX445 CCD, 1292 x 964, global
shutter, 30 fps, Appendix E) would deliver them when hardware-triggered at feed-encoder counts
(section 4.6.1):

* surface: the profile z(x) extruded across the rows (the planed surface is a cylinder along the
  knife axis, section 4.2.2: q = 0), plus small fibre roughness elongated along the grain, and
  a point-by-point albedo field per species (``albedo``);
* optics: Appendix A's focal length and k1 (OpenCV's normalised-coordinate convention), the
  principal point at the sensor centre (Appendix A's [329, 246] is the centre of the old
  659 x 493 sensor, fixed, not estimated: its uncertainty is 0), spatial resolution from the
  52 mm field of view (Appendix A): 1292 / 52 = 24.85 px/mm;
* exposure: the workpiece moves v * t during the lit time t (the exposure, or a strobe pulse inside
  it: motion blur, section 4.6.2), each pixel integrates its footprint over it (a box of one pixel
  convolved with a box of v * t); the signal scales with t (times a strobe's overdrive); shot
  noise, read noise, PRNU, gain, 8-bit or 12-bit ADC.  Frame rate, rows read out and whether a
  set-up can work at a feed speed: ``camera_setup``;
* triggering: frames at encoder counts; the table has moved count * mm_per_count (0.2425 px per
  count, section 4.6.1, by default), plus trigger latency and jitter; optional conveyor slip
  (section 4.7) makes the workpiece lag the encoder;
* line scan (``CameraSim.line_scan``): the centre column as a line sensor, one line per encoder
  trigger, the lights alternating line by line: the two lights' lines form a pair half a column
  apart (eq. 4.15 with the line pitch).

Geometry.  Machine coordinate m along the feed, from the cutterhead axis; the camera axis at
m = ``view_offset_mm``.  A workpiece point with workpiece x (the project's frame: the table
position when that point was cut, + = feed direction) is at m = P - x when the table is at P.
Image columns run along the feed (the workpiece moves towards higher column index), so a
column further along the image sees a smaller workpiece x: the image x axis is -x.
Pure numpy/OpenCV, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from . import albedo as albedo_mod
from .camera_config import (APPENDIX_A_FOCAL_PX, APPENDIX_A_FOV_MM, APPENDIX_A_K1, THESIS_PX_PER_COUNT,  # noqa: F401
                            CameraConfig, CameraSimError)
from .lighting import AZIMUTHS_DEG, ZENITH_DEG, light_matrix
from .line_scan import LineScan
from .line_scan import line_scan as _line_scan
from .near_light import LightGeometry

__all__ = ["CameraConfig", "LightConfig", "MotionConfig", "Scene", "SimFrame", "CameraSim", "LineScan",
           "make_scene", "trigger_step_counts", "CameraSimError"]  # SceneTrack (built on this module): scene_track

@dataclass(frozen=True)
class LightConfig:
    """Lights at one zenith angle (sections 4.4-4.5): collimated, or at ``positions_mm`` (``near_light``'s
    camera frame) with their irradiance 1/r^2 (1 at the field centre) and an LED fall-off cos^m."""

    zenith_deg: float = ZENITH_DEG
    azimuths_deg: tuple[float, ...] = AZIMUTHS_DEG
    intensities: tuple[float, ...] = (1.0, 1.0, 1.0)  # "approximately equal" (section 4.2.2)
    positions_mm: tuple | None = None
    falloff_exponent: float = 0.0  # m of cos^m(angle off the LED's axis, aimed at the field centre)

    @property
    def geometry(self) -> LightGeometry:
        return LightGeometry(self.zenith_deg, tuple(self.azimuths_deg), self.positions_mm)

    def intensity(self, index: int) -> float:
        return float(self.intensities[index]) if index < len(self.intensities) else 1.0


@dataclass(frozen=True)
class MotionConfig:
    """How the workpiece really moves compared with what the encoder says."""

    slip_fraction: float = 0.0  # mean slip of the workpiece on the belt (section 4.7)
    slip_sd_fraction: float = 0.0  # random slip, relative sd of the travel between two frames
    encoder_scale_error: float = 0.0  # true mm/count = nominal * (1 + this)


@dataclass
class Scene:
    """The cut surface on a workpiece grid (x = workpiece x, w = across the rows, mm)."""

    x0_mm: float
    dx_mm: float  # profile sampling (fine: camera pixel / oversample)
    height_um: np.ndarray  # z(x), um
    albedo: albedo_mod.AlbedoField  # pixel-spaced, u = workpiece x
    roughness_um: np.ndarray | None  # on the albedo grid (rows w, cols x)
    diffuse_fraction: float = 0.0  # kappa of ``lighting.lambert``
    belt_albedo: float = 0.05  # what the camera sees beyond the workpiece ends
    slope: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        h = np.asarray(self.height_um, np.float64)
        self.height_um = h
        self.slope = np.gradient(h * 1e-3, self.dx_mm)  # dz/dx, workpiece frame
        if self.roughness_um is not None:
            r = np.asarray(self.roughness_um, np.float64) * 1e-3
            d = self.albedo.du_mm
            gw, gx = np.gradient(r, self.albedo.dw_mm, d)
            self._rough_p = gx.astype(np.float32)  # dr/dx (workpiece frame)
            self._rough_q = gw.astype(np.float32)  # dr/dw (rows)
        else:
            self._rough_p = self._rough_q = None

    @property
    def x_range_mm(self) -> tuple[float, float]:
        return self.x0_mm, self.x0_mm + self.dx_mm * (self.height_um.size - 1)


def make_scene(x_mm, height_um, *, camera: CameraConfig | None = None, species="beech",
               albedo_sd=None, lights: LightConfig | None = None, exposure_s: float = 1e-3,
               gain_db: float | None = None, roughness_um: float = 0.2,
               diffuse_fraction: float = 0.0, margin_rows_mm: float = 1.0, seed: int = 0) -> Scene:
    """A scene from a profile (x_mm, height_um in the workpiece frame, e.g. ECAT or ground truth).

    The albedo is calibrated so that the three-image composite albedo (eq. 4.4) measured by
    this camera at ``exposure_s``/``gain_db`` has the section-4.5 spread ``albedo_sd``
    (default: the species' Table 4.1 calibration value).  ``roughness_um`` is the rms of a fibre
    roughness elongated along the grain (1 mm along, 0.05 mm across).
    """
    cam = (camera or CameraConfig()).validate()
    lights = lights or LightConfig()
    x = np.asarray(x_mm, np.float64)
    h = np.asarray(height_um, np.float64)
    if x.ndim != 1 or x.size < 2 or h.shape != x.shape or not np.all(np.diff(x) > 0):
        raise CameraSimError(f"profile: got x {x.shape}, height {h.shape}; expected two 1-D arrays "
                             "of the same length with strictly increasing x")
    if not (np.all(np.isfinite(h))):
        raise CameraSimError("profile height_um: expected finite values (NaN/inf found)")
    pix = 1.0 / cam.px_per_mm
    dx = pix / cam.oversample
    n = int(math.floor((x[-1] - x[0]) / dx)) + 1
    xf = x[0] + dx * np.arange(n)
    hf = np.interp(xf, x, h)
    half_rows_mm = (cam.height_px / 2.0 + 4.0) * pix + margin_rows_mm
    tex = albedo_mod.species_texture(species)
    noise_rel = _composite_noise_rel(cam, lights, exposure_s, gain_db, tex.base_albedo)
    field_ = albedo_mod.make_albedo(tex, (x[0], x[-1]), (-half_rows_mm, half_rows_mm), pix,
                                    target_sd=albedo_sd, noise_rel=noise_rel, seed=seed,
                                    calibration_shape=(cam.height_px, cam.width_px))
    rough = None
    if roughness_um:
        rng = np.random.default_rng(seed + 101)
        white = rng.standard_normal(field_.values.shape).astype(np.float32)
        sx, sy = 1.0 / pix / 2.355, max(0.05 / pix / 2.355, 0.5)
        rough = cv2.GaussianBlur(white, (0, 0), sigmaX=sx, sigmaY=sy, borderType=cv2.BORDER_REFLECT)
        rough *= roughness_um / max(float(rough.std()), 1e-12)
    return Scene(float(xf[0]), dx, hf, field_, rough, diffuse_fraction)


def _pixel_noise_e(cam: CameraConfig, electrons, gain_db=None):
    """Temporal noise sd [e-] of a pixel holding ``electrons`` (shot, read, quantisation)."""
    gain = _dn_per_e(cam, gain_db)
    return np.sqrt(electrons + cam.read_noise_e ** 2 + (1.0 / gain) ** 2 / 12.0)


def _dn_per_e(cam: CameraConfig, gain_db=None) -> float:
    g = cam.gain_db if gain_db is None else gain_db
    return cam.max_dn / cam.full_well_e * 10.0 ** (g / 20.0)


def _composite_noise_rel(cam, lights, exposure_s, gain_db, base_albedo) -> float:
    """Relative noise of one composite-albedo pixel (eq. 4.4) of a flat surface."""
    az = tuple(lights.azimuths_deg[:3])
    if len(az) < 3:
        return cam.prnu
    s = light_matrix(lights.zenith_deg, az)
    m = np.linalg.inv(s)
    cos_s = math.cos(math.radians(lights.zenith_deg))
    e = cam.signal_e_per_s * cam.light_s(exposure_s) * base_albedo
    temporal = float(_pixel_noise_e(cam, e, gain_db)) / e
    amp = math.sqrt(float(np.sum((m[2] * cos_s) ** 2)))  # d eta / d I_k for n = z
    return math.sqrt((amp * temporal) ** 2 + cam.prnu ** 2)


def trigger_step_counts(speed_mm_s: float, camera: CameraConfig | None = None,
                        frame_interval_s: float | None = None) -> int:
    """Encoder counts between two triggers so that frames are at least one frame period apart."""
    cam = camera or CameraConfig()
    dt = 1.0 / cam.fps if frame_interval_s is None else frame_interval_s
    if speed_mm_s <= 0:
        return 1
    return int(math.ceil(speed_mm_s * dt / cam.mm_per_count - 1e-9))


@dataclass(frozen=True)
class SimFrame:
    """One simulated frame, with what a real camera driver would report and the truth."""

    image: np.ndarray  # (rows, cols) uint8, or uint16 holding 12-bit data
    light_index: int
    azimuth_deg: float
    zenith_deg: float
    encoder_count: int
    exposure_s: float
    px_per_mm: float
    table_mm: float  # true table (workpiece) position at mid-exposure [simulation truth]
    speed_mm_s: float


class CameraSim:
    """Renders frames of a ``Scene``; stateful only for the random slip and the noise stream."""

    def __init__(self, scene: Scene, camera: CameraConfig | None = None,
                 lights: LightConfig | None = None, motion: MotionConfig | None = None,
                 view_offset_mm: float = 0.0, seed: int = 0):
        self.scene = scene
        self.camera = (camera or CameraConfig()).validate()
        self.lights = lights or LightConfig()
        self.motion = motion or MotionConfig()
        self.view_offset_mm = float(view_offset_mm)
        self.rng = np.random.default_rng(seed)
        cam = self.camera
        h, w = cam.height_px, cam.width_px
        # Where each (distorted) pixel looks: undistort every pixel centre (inverse of eq. 4.11).
        jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([jj.ravel(), ii.ravel()], axis=1).reshape(-1, 1, 2)
        k = cam.camera_matrix
        und = cv2.undistortPoints(pts, k, np.asarray(cam.dist_coeffs, np.float64), P=k)
        und = und.reshape(h, w, 2)
        cx, cy = cam.principal
        self._obj_x_mm = (und[..., 0] - cx) / cam.px_per_mm  # along the feed from the axis
        self._obj_y_mm = (und[..., 1] - cy) / cam.px_per_mm
        self._prnu = (1.0 + cam.prnu * self.rng.standard_normal((h, w))).astype(np.float32)
        self._slip_mm = 0.0
        self._last_count = None

    # ---- geometry -------------------------------------------------------------------------
    def view_range_mm(self, table_mm: float, blur_mm: float = 0.0) -> tuple[float, float]:
        """Workpiece x range every pixel sees with the table at ``table_mm`` at mid-exposure,
        widened by the motion blur and the renderer's few pixels of padding."""
        pad = abs(float(blur_mm)) + 5.0 / self.camera.px_per_mm
        base = float(table_mm) - self.view_offset_mm
        return (base - float(self._obj_x_mm.max()) - pad, base - float(self._obj_x_mm.min()) + pad)

    def workpiece_x_mm(self, image_x_mm, table_mm: float):
        """Workpiece x seen at undistorted image x (mm from column 0) with the table at P."""
        cx = self.camera.principal[0] / self.camera.px_per_mm
        return table_mm - self.view_offset_mm - (np.asarray(image_x_mm) - cx)

    def table_mm_for_count(self, encoder_count: int) -> float:
        """Where the workpiece really is when the encoder reads ``encoder_count`` (slip included)."""
        mot = self.motion
        nominal = encoder_count * self.camera.mm_per_count * (1.0 + mot.encoder_scale_error)
        if self._last_count is not None and mot.slip_sd_fraction:
            travel = abs(encoder_count - self._last_count) * self.camera.mm_per_count
            self._slip_mm += mot.slip_sd_fraction * travel * self.rng.standard_normal()
        self._last_count = encoder_count
        return nominal * (1.0 - mot.slip_fraction) + self._slip_mm

    # ---- rendering ------------------------------------------------------------------------
    def radiance(self, table_mm: float, light_index: int, blur_mm: float = 0.0) -> np.ndarray:
        """Noise-free image radiance (I_o rho shading, eq. 4.1) with the table at ``table_mm``
        at mid-exposure and motion blur ``blur_mm`` (distance travelled during the exposure)."""
        # Workpiece x of every pixel: x = P - m_cam - obj_x.
        return self._radiance_at((table_mm - self.view_offset_mm) - self._obj_x_mm, self._obj_y_mm,
                                 light_index, blur_mm, self._obj_x_mm)

    def _radiance_at(self, xw, yw, light_index: int, blur_mm: float, image_x_mm) -> np.ndarray:
        """Radiance of the pixels looking at workpiece x ``xw`` and across-feed ``yw`` (mm, same shape; image x
        ``image_x_mm`` from the axis), each integrating one pixel along x and the blur ``blur_mm``.  Near lights:
        the shading's three terms rho (-p, -q, 1) / N are blurred and resampled, then weighed by each pixel's
        light vector and irradiance (eq. 4.1)."""
        sc, cam, lights = self.scene, self.camera, self.lights
        if not 0 <= light_index < len(lights.azimuths_deg):
            raise CameraSimError(f"light_index: got {light_index}; "
                                 f"expected 0..{len(lights.azimuths_deg) - 1}")
        alb = sc.albedo
        os_ = cam.oversample
        pad = abs(blur_mm) + 4.0 / cam.px_per_mm
        lo, hi = float(xw.min()) - pad, float(xw.max()) + pad
        k0 = int(math.floor((lo - alb.u0_mm) / alb.du_mm))
        k1 = int(math.ceil((hi - alb.u0_mm) / alb.du_mm)) + 1
        nw, nu = alb.values.shape
        ka, kb = max(k0, 0), min(k1, nu)
        near = lights.positions_mm is not None
        belt = sc.belt_albedo * lights.intensity(light_index) * math.cos(math.radians(lights.zenith_deg))
        if kb - ka < 2 and not near:  # the workpiece is out of view
            return np.full(xw.shape, belt, np.float32)
        belt_v = [0.0, 0.0, sc.belt_albedo] + ([sc.belt_albedo] if sc.diffuse_fraction else [])  # near: flat belt
        if kb - ka < 2:
            return self._near_pixels(np.zeros(xw.shape + (len(belt_v),), np.float32) + np.float32(belt_v),
                                     light_index, image_x_mm, yw)
        # Fine grid along x (cv2.resize linear: fine sample m sits at src (m + 0.5)/os - 0.5).
        src = alb.values[:, ka:kb]
        nf = (kb - ka) * os_
        up = lambda a: cv2.resize(a, (nf, nw), interpolation=cv2.INTER_LINEAR)  # noqa: E731
        rho = up(src)
        xf0 = alb.u0_mm + (ka + 0.5 / os_ - 0.5) * alb.du_mm
        dxf = alb.du_mm / os_
        xf = xf0 + dxf * np.arange(nf)
        inside = (xf >= sc.x_range_mm[0]) & (xf <= sc.x_range_mm[1])
        slope_w = np.interp(xf, sc.x0_mm + sc.dx_mm * np.arange(sc.slope.size), sc.slope)
        # Image x runs along -x (module docstring): p = dz/d(image x) = -dz/dx.
        p = (-slope_w).astype(np.float32)[None, :]
        if sc._rough_p is not None:
            p = p - up(np.ascontiguousarray(sc._rough_p[:, ka:kb]))
            q = up(np.ascontiguousarray(sc._rough_q[:, ka:kb]))
        else:
            q = np.float32(0.0)
        if near:      # rho (-p, -q, 1) / N (+ rho for kappa): weighed per pixel after the resampling
            inv_n = rho / np.sqrt(p * p + q * q + np.float32(1.0))
            terms = [-p * inv_n, -q * inv_n, np.broadcast_to(inv_n, rho.shape)] + ([rho] if sc.diffuse_fraction else [])
            rad = np.ascontiguousarray(np.dstack(terms), np.float32)
            if not inside.all():
                rad[:, ~inside] = belt_v
        else:
            s = light_matrix(lights.zenith_deg, [lights.azimuths_deg[light_index]])[0]
            shade = (-p * np.float32(s[0]) - q * np.float32(s[1]) + np.float32(s[2]))
            shade /= np.sqrt(p * p + q * q + np.float32(1.0))  # eq. 4.1
            np.maximum(shade, 0.0, out=shade)
            if sc.diffuse_fraction:
                shade = (1.0 - sc.diffuse_fraction) * shade + np.float32(sc.diffuse_fraction * s[2])
            rad = rho * shade * np.float32(lights.intensity(light_index))
            if not inside.all():
                rad[:, ~inside] = belt
        # Pixel footprint (one pixel along x) and motion blur: one box each, convolved.
        kern = _box_kernel(os_) if os_ > 1 else np.ones(1)
        if blur_mm:
            kern = np.convolve(kern, _box_kernel(abs(blur_mm) / dxf))
        if kern.size > 1:
            rad = cv2.sepFilter2D(rad, cv2.CV_32F, kern.astype(np.float32).reshape(1, -1),
                                  np.ones((1, 1), np.float32), borderType=cv2.BORDER_REPLICATE)
        map_x = ((xw - xf0) / dxf).astype(np.float32)
        map_y = ((yw - alb.w0_mm) / alb.dw_mm).astype(np.float32)
        if not near:
            return cv2.remap(rad, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=float(belt))
        out = cv2.remap(rad, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=tuple(belt_v))
        return self._near_pixels(out.reshape(xw.shape + (len(belt_v),)), light_index, image_x_mm, yw)

    def _near_pixels(self, terms, light_index: int, image_x_mm, yw) -> np.ndarray:
        """Radiance from the resampled shading terms under a light at a position (eq. 4.1 per pixel)."""
        lights, kappa = self.lights, self.scene.diffuse_fraction if self.scene is not None else 0.0
        g = lights.geometry
        sx, sy, sz, e = g.vectors(light_index, image_x_mm, yw)
        shade = np.maximum(terms[..., 0] * sx + terms[..., 1] * sy + terms[..., 2] * sz, 0.0)
        if kappa:
            shade = (1.0 - kappa) * shade + kappa * terms[..., 3] * sz
        e = e * g.falloff(light_index, image_x_mm, yw, lights.falloff_exponent)
        return (shade * e * np.float32(lights.intensity(light_index))).astype(np.float32)

    def frame(self, encoder_count: int, light_index: int, *, speed_mm_s: float = 0.0,
              exposure_s: float | None = None, gain_db: float | None = None,
              table_mm: float | None = None) -> SimFrame:
        """The frame triggered when the feed encoder reaches ``encoder_count``.

        The table is where the encoder says (plus slip, ``MotionConfig``) when the trigger
        fires; the shutter opens after the trigger latency (+ jitter) and stays open
        ``exposure_s`` (default ``CameraConfig.exposure_us``) while the workpiece moves at
        ``speed_mm_s`` (feed direction).  With a strobe (``CameraConfig.strobe_us``) the light is
        a pulse ``strobe_delay_us`` after the shutter opens (+ the driver's jitter), clipped to the
        shutter window; no ambient light (an enclosed machine).  The image integrates the light
        over the lit time: blur v * t_lit, signal ~ t_lit (times the strobe overdrive).  The
        frame reports t_lit as its exposure, so v (latency + t_lit / 2) is its mid-exposure offset
        (exact for a strobe at the shutter opening).  ``table_mm`` overrides the trigger position.
        """
        cam = self.camera
        if exposure_s is None:
            exposure_s = cam.exposure_us * 1e-6
        if not (isinstance(exposure_s, (int, float)) and 0 < exposure_s <= 1.0):
            raise CameraSimError(f"exposure_s: got {exposure_s!r}; expected 0 < t <= 1 s "
                                 "(the camera allows 35 us - 67 s)")
        p_trig = self.table_mm_for_count(int(encoder_count)) if table_mm is None else float(table_mm)
        shutter_s = cam.trigger_latency_s + cam.trigger_jitter_s * self.rng.standard_normal()
        if cam.strobe_us:
            pulse_s, delay_s = cam.strobe_us * 1e-6, cam.strobe_delay_us * 1e-6
            if delay_s + pulse_s > exposure_s * (1 + 1e-9):
                raise CameraSimError(f"strobe: {cam.strobe_delay_us:g} us delay + {cam.strobe_us:g} us pulse; "
                                     f"expected inside the {exposure_s * 1e6:g} us exposure")
            start = shutter_s + delay_s + cam.strobe_jitter_s * self.rng.standard_normal()
            lo, hi = max(start, shutter_s), min(start + pulse_s, shutter_s + exposure_s)
            lit_s, mid_s, light = max(hi - lo, 0.0), 0.5 * (lo + hi), cam.strobe_overdrive
        else:
            lit_s, mid_s, light = float(exposure_s), shutter_s + exposure_s / 2.0, 1.0
        p_mid = p_trig + speed_mm_s * mid_s
        rad = self.radiance(p_mid, light_index, speed_mm_s * lit_s)
        dn = self._expose(rad, light * lit_s, self._prnu, gain_db)
        return SimFrame(dn, int(light_index),
                        float(self.lights.azimuths_deg[light_index]), float(self.lights.zenith_deg),
                        int(encoder_count), float(lit_s), cam.px_per_mm, p_mid, float(speed_mm_s))


    def _expose(self, rad, light_s: float, prnu, gain_db=None) -> np.ndarray:
        """Digital numbers of radiance ``rad`` collected for ``light_s`` seconds of the continuous light:
        electrons (with the fixed pattern ``prnu``), shot and read noise, full well, gain, ADC."""
        cam = self.camera
        cos_s = math.cos(math.radians(self.lights.zenith_deg))
        electrons = rad * np.float32(cam.signal_e_per_s * light_s / cos_s) * prnu
        # Shot and read noise (Gaussian approximation of Poisson; quantisation comes from rint).
        noise = np.sqrt(np.maximum(electrons, 0.0) + np.float32(cam.read_noise_e ** 2))
        electrons = electrons + noise * self.rng.standard_normal(electrons.shape, np.float32)
        np.clip(electrons, 0.0, cam.full_well_e, out=electrons)
        dn = np.rint(electrons * np.float32(_dn_per_e(cam, gain_db)))
        np.clip(dn, 0, cam.max_dn, out=dn)
        return dn.astype(cam.dtype)

    def line_scan(self, first_count: int, lines: int, step_counts: int, *, speed_mm_s: float,
                  exposure_s: float, light_gain: float = 1.0, gain_db: float | None = None) -> LineScan:
        """A line-scan camera with the lights alternating line by line (``line_scan.line_scan``)."""
        return _line_scan(self, first_count, lines, step_counts, speed_mm_s=speed_mm_s, exposure_s=exposure_s,
                          light_gain=light_gain, gain_db=gain_db)


def _box_kernel(width_samples: float) -> np.ndarray:
    """Normalised centred box of fractional width (in samples) for a piecewise-constant signal."""
    w = max(float(width_samples), 1e-9)
    half = w / 2.0
    m = int(math.ceil(half - 0.5))
    k = np.arange(-m, m + 1, dtype=np.float64)
    lo = np.maximum(k - 0.5, -half)
    hi = np.minimum(k + 0.5, half)
    weights = np.clip(hi - lo, 0.0, None)
    return weights / weights.sum()

