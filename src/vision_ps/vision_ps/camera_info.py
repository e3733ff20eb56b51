"""sensor_msgs/CameraInfo fields of the camera model (``camera_sim.CameraConfig``), no ROS.

The model is OpenCV's pinhole camera with Brown distortion (thesis eq. 4.11; eq. 4.12 is its k1-only case), on
normalised image coordinates ((u - c) / f, Appendix A's Caltech-toolbox convention), which is ROS's
``plumb_bob``: D = [k1, k2, p1, p2, k3], K = [fx 0 cx; 0 fy cy; 0 0 1], R = I (a monocular camera), P = [K | 0].
fx and fy are Appendix A's focal lengths in pixels (4602.48, 4606.13: not equal, kept as calibrated); the
principal point is the sensor centre ((W - 1) / 2, (H - 1) / 2), as the camera simulation and ``dps_pipeline``
(``ps_equations.default_camera_matrix``) both use.  The frame is ``OPTICAL_FRAME`` (REP-103 optical: z forward
out of the lens, x right = increasing column = the feed direction, y down = increasing row).

Image data: mono8 for 8-bit frames; 12-bit frames are mono16, the 12 bits in the low bits of each
little-endian 16-bit word (values 0..4095, the top 4 bits zero, not scaled to 65535).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from planer_tools import frames

from .camera_sim import CameraConfig

__all__ = ["OPTICAL_FRAME", "DISTORTION_MODEL", "camera_info_fields", "distortion_vector"]

OPTICAL_FRAME = frames.CAMERA_OPTICAL
DISTORTION_MODEL = "plumb_bob"


def distortion_vector(dist_coeffs) -> list[float]:
    """[k1, k2, p1, p2, k3] from a k1 alone (eq. 4.12) or OpenCV's first five coefficients (eq. 4.11)."""
    d = np.atleast_1d(np.asarray(dist_coeffs, np.float64))
    if d.size == 1:
        return [float(d[0]), 0.0, 0.0, 0.0, 0.0]
    if d.size < 4 or np.any(d[5:]):
        raise ValueError(f"dist_coeffs: got {d.size} coefficients {d.tolist()}; expected k1 alone or "
                         "k1, k2, p1, p2[, k3] (plumb_bob has no rational terms)")
    return [float(v) for v in np.concatenate([d[:5], np.zeros(5 - min(d.size, 5))])]


def camera_info_fields(camera: CameraConfig, width_px: int | None = None, height_px: int | None = None) -> dict:
    """The CameraInfo fields (width, height, distortion_model, d, k, r, p) of ``camera``, row-major lists.

    ``width_px``/``height_px``: the image's size when it differs from the model's (a device frame): the
    principal point is then that image's centre unless the model fixes one.
    """
    cam = camera
    if (width_px, height_px) != (None, None):
        cam = replace(camera, width_px=int(width_px or camera.width_px), height_px=int(height_px or camera.height_px))
    k = cam.camera_matrix
    p = np.hstack([k, np.zeros((3, 1))])
    return {"width": int(cam.width_px), "height": int(cam.height_px), "distortion_model": DISTORTION_MODEL,
            "d": distortion_vector(cam.dist_coeffs), "k": [float(v) for v in k.ravel()],
            "r": [float(v) for v in np.eye(3).ravel()], "p": [float(v) for v in p.ravel()]}
