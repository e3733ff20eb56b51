"""The eddy-current probe frame of the topic contract (thesis eq. 6.1), for drivers and controllers alike.

Probes a, b sit 45 deg from the actuator axes; actuator frame x_a = horizontal (A-C axis, along the
workpiece x), y_a = vertical (B-D axis, + up). Pure Python, no ROS.
"""
import math


def sensor_to_actuator_um(x_s_um: float, y_s_um: float, angle_rad: float = math.pi / 4):
    """Eq. 6.1: probe readings (a, b) -> (horizontal x_a, vertical y_a)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x_s_um - s * y_s_um, s * x_s_um + c * y_s_um


def actuator_to_sensor_um(x_a_um: float, y_a_um: float, angle_rad: float = math.pi / 4):
    """Inverse of eq. 6.1: what the probes read for a displacement (x_a, y_a)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * x_a_um + s * y_a_um, -s * x_a_um + c * y_a_um
