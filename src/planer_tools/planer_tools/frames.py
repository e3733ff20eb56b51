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

CUTTERHEAD = "cutterhead"
ACTUATOR = "actuator"
SENSOR = "sensor"
WORKPIECE = "workpiece"
CAMERA_OPTICAL = "camera_optical"
ENCODER = "encoder"            # rotating with the spindle, from the index pulse: no static transform
FIXED_FRAMES = (CUTTERHEAD, ACTUATOR, SENSOR, WORKPIECE, CAMERA_OPTICAL)
SENSOR_ANGLE_RAD = math.pi / 4  # probes from the actuator axes


def sensor_to_actuator_um(x_s_um: float, y_s_um: float, angle_rad: float = SENSOR_ANGLE_RAD):
    """Eq. 6.1: probe readings (a, b) -> (horizontal x_a, vertical y_a)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x_s_um - s * y_s_um, s * x_s_um + c * y_s_um


def actuator_to_sensor_um(x_a_um: float, y_a_um: float, angle_rad: float = SENSOR_ANGLE_RAD):
    """Inverse of eq. 6.1: what the probes read for a displacement (x_a, y_a)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x_a_um + s * y_a_um, -s * x_a_um + c * y_a_um
