"""The machine's frames (``frame_id`` of every stamped message, /tf_static) and the probe frame (eq. 6.1).

Fixed frames, REP 103 (x forward, y left, z up; optical: z out of the lens, x right, y down):
- ``cutterhead``: on the spindle axis at the cutterhead (not rotating); x = feed direction, z = up, y along
  the spindle axis.  The root of the machine's tree.  ControllerStatus and RunoutReference (run-outs, radial
  at the knife tips) are in it.
- ``actuator``: at the front bearing, x_a = horizontal (A-C axis, along the workpiece x), y_a = vertical (B-D
  axis, + up), z_a = x_a x y_a.  ActuatorCommand's voltages.
- ``sensor``: the eddy-current probes a, b at the front bearing, 45 deg from the actuator axes (about z_a).
  SpindleSample (its angle is in the rotating ``encoder`` frame, not on /tf_static).
- ``workpiece``: on the cut surface below the spindle axis (one knife radius), axes as ``cutterhead``;
  x = table position when a point was cut.  FeedSample, SurfaceProfile, SurfaceQuality, DefectDiagnosis.
- ``camera_optical``: the camera ``cutterhead_offset_mm`` downstream, looking down at the surface.
Pure Python, no ROS.
"""
import math

from .machine_facts import SENSOR_ANGLE_RAD  # probes from the actuator axes (eq. 6.1)

CUTTERHEAD = "cutterhead"
ACTUATOR = "actuator"
SENSOR = "sensor"
WORKPIECE = "workpiece"
CAMERA_OPTICAL = "camera_optical"
ENCODER = "encoder"            # rotating with the spindle, from the index pulse: no static transform
FIXED_FRAMES = (CUTTERHEAD, ACTUATOR, SENSOR, WORKPIECE, CAMERA_OPTICAL)


def sensor_to_actuator_um(x_s_um: float, y_s_um: float, angle_rad: float = SENSOR_ANGLE_RAD):
    """Eq. 6.1: probe readings (a, b) -> (horizontal x_a, vertical y_a)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x_s_um - s * y_s_um, s * x_s_um + c * y_s_um


def actuator_to_sensor_um(x_a_um: float, y_a_um: float, angle_rad: float = SENSOR_ANGLE_RAD):
    """Inverse of eq. 6.1: what the probes read for a displacement (x_a, y_a)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x_a_um + s * y_a_um, -s * x_a_um + c * y_a_um


def _quaternion(axis: str, angle_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``angle_rad`` about the parent's ``axis``."""
    s, c = math.sin(angle_rad / 2), math.cos(angle_rad / 2)
    return {"x": (s, 0.0, 0.0, c), "y": (0.0, s, 0.0, c), "z": (0.0, 0.0, s, c)}[axis]


def static_transforms(knife_radius_mm: float, cutterhead_offset_mm: float, camera_distance_mm: float,
                      front_bearing_mm: float = 0.0) -> list[tuple[str, str, tuple, tuple]]:
    """(parent, child, translation [m], rotation quaternion (x, y, z, w)) of every fixed frame, as /tf_static
    carries them (child in parent: p_parent = R p_child + t).

    ``knife_radius_mm``: the cut surface below the spindle axis; ``cutterhead_offset_mm``: the camera axis
    downstream (+x) of the cutterhead's; ``camera_distance_mm``: the lens above the surface;
    ``front_bearing_mm``: the actuator and probe plane along the spindle axis (+y) from the cutterhead.
    A bad value is a ValueError naming it."""
    for name, value in (("knife_radius_mm", knife_radius_mm), ("camera_distance_mm", camera_distance_mm)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} = {value}: expected a positive length in mm")
    for name, value in (("cutterhead_offset_mm", cutterhead_offset_mm), ("front_bearing_mm", front_bearing_mm)):
        if not math.isfinite(value):
            raise ValueError(f"{name} = {value}: expected a finite length in mm")
    mm = 1e-3
    return [
        # actuator: x_a along the feed, y_a up: the cutterhead frame rolled +90 deg about x
        (CUTTERHEAD, ACTUATOR, (0.0, front_bearing_mm * mm, 0.0), _quaternion("x", math.pi / 2)),
        # sensor: eq. 6.1, (x_a, y_a) = Rz(45 deg) (a, b)
        (ACTUATOR, SENSOR, (0.0, 0.0, 0.0), _quaternion("z", SENSOR_ANGLE_RAD)),
        (CUTTERHEAD, WORKPIECE, (0.0, 0.0, -knife_radius_mm * mm), (0.0, 0.0, 0.0, 1.0)),
        # optical: z down into the surface, x along the feed, y across it: rolled 180 deg about x
        (WORKPIECE, CAMERA_OPTICAL, (cutterhead_offset_mm * mm, 0.0, camera_distance_mm * mm),
         _quaternion("x", math.pi)),
    ]
