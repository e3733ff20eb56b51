"""The simulator's ground truth as messages: the cut surface (SurfaceProfile, source GROUND_TRUTH) and its
exact cuttermarks (SurfaceQuality: knife and turn of each mark, eq. 8.2 over the profile's revolutions).

Never mixed with the camera's measurement: they go on their own topics.  Message types only, no rclpy.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time

from planer_msgs.msg import MachiningParameters, SurfaceProfile, SurfaceQuality
from planer_tools import frames
from planer_tools.surface_stats import has_own_trough, rmax, width_sd_mm


def stamp(time_s: float) -> Time:
    """builtin_interfaces/Time of a plant time [s]."""
    sec = int(math.floor(time_s))
    return Time(sec=sec, nanosec=int(round((time_s - sec) * 1e9)) % 1_000_000_000)


def profile_message(profile, time_s: float, machining: MachiningParameters) -> SurfaceProfile:
    """The cut profile as a SurfaceProfile in the workpiece frame, stamped with the plant time."""
    msg = SurfaceProfile(source=SurfaceProfile.SOURCE_GROUND_TRUTH, sample_spacing_mm=profile.spacing_mm,
                         start_position_mm=profile.start_position_mm,
                         heights=profile.heights_um.tolist(), normalised=False, params=machining)
    msg.header.stamp = stamp(time_s)
    msg.header.frame_id = frames.WORKPIECE
    return msg


def quality_message(profile, header, machining: MachiningParameters, revs_per_profile: int) -> SurfaceQuality:
    """The profile's cuttermarks exactly as ECAT cut them (section 3.5), with the knife and turn of each,
    eq. 8.2 over the profile's revolutions (vanished marks count as width 0)."""
    t = profile.surface.marks
    offset = profile.start_position_mm - float(profile.surface.x_mm[0])   # ECAT x -> workpiece x
    own = has_own_trough(t.left_um, t.right_um, t.bottom_um)   # slivers' lowest points are cusps
    p = machining
    pitch = p.feed_speed_mm_s / (p.knife_count * p.spindle_speed_rpm / 60.0)   # eq. 3.1
    expected = p.knife_count * revs_per_profile
    return SurfaceQuality(
        header=header, source=SurfaceProfile.SOURCE_GROUND_TRUTH, mark_x_mm=(t.x_mm + offset).tolist(),
        mark_width_mm=t.width_mm.tolist(), mark_height_um=t.height_um.tolist(), heights_normalised=False,
        mark_knife=t.knife.tolist(), mark_revolution=(profile.first_revolution + t.revolution).tolist(),
        desired_pitch_mm=float(pitch), width_sd_mm=width_sd_mm(t.width_mm, pitch, expected),
        rmax_um=rmax(profile.heights_um), visible_knives=list(profile.surface.visible_knives),
        mark_left_mm=(t.left_mm + offset).tolist(), mark_right_mm=(t.right_mm + offset).tolist(),
        mark_bottom_um=np.where(own, t.bottom_um, np.nan).tolist())
