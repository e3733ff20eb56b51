"""Declaring ROS parameters with descriptors in one line each (the demo nodes' style, less repetition).

Kept free of node logic so every package's node declares parameters the same way.
"""
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


def declare(node, name: str, default, description: str, *, float_range=None, int_range=None,
            read_only: bool = False):
    """Declare `name` with a description (and optional range) and return its current value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                              to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        descriptor.integer_range = [IntegerRange(from_value=int(int_range[0]), to_value=int(int_range[1]), step=1)]
    return node.declare_parameter(name, default, descriptor).value
