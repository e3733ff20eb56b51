"""A line-scan camera with the lights alternating line by line (``CameraSim.line_scan``), the set-up
industrial scanners use: the centre column of the simulated camera as a line sensor (thesis section 4.6).
Pure numpy, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera_config import CameraSimError

__all__ = ["LineScan", "line_scan"]


@dataclass(frozen=True)
class LineScan:
    """Two line-scan images under alternating lights (``CameraSim.line_scan``)."""

    image1: np.ndarray       # light 0's lines (last line first)
    image2: np.ndarray       # light 1's lines (last line first)
    px_per_mm: float         # along the feed: one column per two lines
    shift_px: float          # a point at column j of image 1 is at column j + shift_px of image 2
    counts: np.ndarray       # trigger count of every line
    table_mm: np.ndarray     # true table position of every line at mid-exposure [simulation truth]


def line_scan(sim, first_count: int, lines: int, step_counts: int, *, speed_mm_s: float,
              exposure_s: float, light_gain: float = 1.0, gain_db: float | None = None) -> LineScan:
    """A line-scan camera with the lights alternating line by line, the set-up industrial scanners use.

    ``sim``: a ``camera_sim.CameraSim``.  The sensor line is the centre column of its camera
    (``height_px`` pixels across the feed, one pixel along it); line k is triggered at encoder count
    ``first_count + k step_counts`` under light k mod 2, exposed ``exposure_s`` after the trigger
    latency (+ jitter) while the workpiece moves (blur v t).  Later lines see larger workpiece x, so
    the lines are stored last first: image x runs along -x as in a frame, column j of image 1 holding
    line 2 (n - 1 - j) (n columns).  ``light_gain``: the line light's irradiance over the area light's
    (a line a few mm wide concentrates the same LEDs).  Returns the two images (columns = that light's
    lines, along the feed as a frame's): a photometric pair whose image 2 sits ``shift_px`` columns
    from image 1 (eq. 4.15 with the line pitch), spatial resolution ``px_per_mm`` along the feed.
    """
    cam = sim.camera
    if not (isinstance(lines, int) and lines >= 32 and lines % 2 == 0):
        raise CameraSimError(f"lines: got {lines!r}; expected an even integer >= 32")
    if not (isinstance(step_counts, int) and step_counts >= 1):
        raise CameraSimError(f"step_counts: got {step_counts!r}; expected an integer >= 1")
    if not (0 < exposure_s <= 1.0 and light_gain > 0):
        raise CameraSimError(f"exposure_s {exposure_s!r}, light_gain {light_gain!r}: expected 0 < t <= 1 s "
                             "and a gain > 0")
    period_s = step_counts * cam.mm_per_count / speed_mm_s if speed_mm_s > 0 else math.inf
    if exposure_s > period_s:
        raise CameraSimError(f"exposure_s {exposure_s * 1e6:g} us: longer than the {period_s * 1e6:.1f} us line "
                             f"period ({step_counts} counts at {speed_mm_s:g} mm/s); expected a shorter exposure "
                             "or more counts per line")
    counts = int(first_count) + step_counts * np.arange(lines)
    trig = np.array([sim.table_mm_for_count(int(c)) for c in counts])
    delay = cam.trigger_latency_s + cam.trigger_jitter_s * sim.rng.standard_normal(lines)
    mid = trig + speed_mm_s * (delay + exposure_s / 2.0)
    centre = int(round(cam.principal[0]))
    yw = sim._obj_y_mm[:, centre:centre + 1]
    x_line = mid - sim.view_offset_mm - float(sim._obj_x_mm[int(round(cam.principal[1])), centre])
    images = []
    for light in (0, 1):
        xw = np.broadcast_to(x_line[light::2][None, :], (cam.height_px, lines // 2))
        rad = sim._radiance_at(np.ascontiguousarray(xw), np.broadcast_to(yw, xw.shape).copy(), light,
                                speed_mm_s * exposure_s, np.broadcast_to(
                                    sim._obj_x_mm[:, centre:centre + 1], xw.shape))
        prnu = np.broadcast_to(sim._prnu[:, centre:centre + 1], rad.shape)   # one sensor line
        # later lines see larger workpiece x: reversed, image x runs along -x as in a frame
        images.append(sim._expose(rad, light_gain * exposure_s, prnu, gain_db)[:, ::-1].copy())
    pitch_mm = step_counts * cam.mm_per_count
    return LineScan(images[0], images[1], 1.0 / (2.0 * pitch_mm), 0.5, counts, mid)
