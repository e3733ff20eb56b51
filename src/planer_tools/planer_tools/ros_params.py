"""Declaring ROS parameters with descriptors in one line each (the demo nodes' style, less repetition).

Kept free of node logic so every package's node declares parameters the same way.  What the user
types on the command line is forgiven where it is unambiguous (``-p rpm:=3000`` for a double,
``[60, 60]`` for a double array) and otherwise refused as a ValueError that names the parameter,
the value and what was expected (``run_node`` prints it in one line); an empty list is refused.
NaN and infinity are refused for every parameter declared with a range.
"""
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from .machine_facts import knife_positions_problem  # noqa: F401  (the nodes' one check, re-exported)


def _expected(default) -> str:
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, float):
        return "a number"
    if isinstance(default, int):
        return "an integer"
    if isinstance(default, str):
        return "a string"
    if isinstance(default, (list, tuple)) and default and isinstance(default[0], float):
        return "a list of numbers, e.g. [1.0, 2.0]"
    if isinstance(default, (list, tuple)):
        return "a list of integers, e.g. [1, 2]"
    return type(default).__name__


def _no_value(name: str, default) -> str:
    return (f"parameter {name} has no value: expected {_expected(default)}"
            + (", not an empty list" if isinstance(default, (list, tuple)) else ""))


def _forgiven(default, given):
    """The override converted to the default's type where that loses nothing, else None."""
    def whole(v):
        return isinstance(v, int) and not isinstance(v, bool)
    if isinstance(default, float) and whole(given):
        return float(given)
    if isinstance(default, (list, tuple)) and default and isinstance(default[0], float) \
            and isinstance(given, (list, tuple)) and given and all(whole(v) for v in given):
        return [float(v) for v in given]
    return None


def _typed_on_command_line(name: str) -> str | None:
    """The text after ``name:=`` in this process's ``-p``/``--param`` arguments (last one wins), or None."""
    import sys
    args, typed = sys.argv, None
    for flag, arg in zip(args, args[1:]):
        if flag in ("-p", "--param") and ":=" in arg:
            key, text = arg.split(":=", 1)
            if key.rsplit(":", 1)[-1] == name:
                typed = text
    return typed


def declare(node, name: str, default, description: str, *, float_range=None, int_range=None,
            read_only: bool = False):
    """Declare `name` with a description (and optional range) and return its current value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                              to_value=float(float_range[1]), step=0.0)]
    if int_range is not None:
        descriptor.integer_range = [IntegerRange(from_value=int(int_range[0]), to_value=int(int_range[1]), step=1)]
    overrides = getattr(node, "_parameter_overrides", {})
    given = overrides[name].value if name in overrides else None
    try:
        try:
            value = node.declare_parameter(name, default, descriptor).value
            if value is None and default is not None:     # `-p name:=[]` arrives as "not set"
                raise ValueError(_no_value(name, default))
            return value
        except InvalidParameterTypeException:
            if isinstance(default, (list, tuple)) and isinstance(given, (bytes, list, tuple)) and len(given) == 0:
                raise ValueError(_no_value(name, default)) from None
            fixed = _forgiven(default, given)
            if fixed is None and isinstance(default, str) and isinstance(given, bool):
                typed = _typed_on_command_line(name)
                if typed is None:
                    raise ValueError(f"parameter {name} = {given!r}: a boolean was given where a string was "
                                     f"expected (YAML reads on/off/yes/no/true/false as booleans; quote it)") from None
                fixed = typed      # `-p mode:=off`: YAML made a boolean of the word the user typed
            if fixed is None:
                raise ValueError(f"parameter {name} = {given!r}: expected {_expected(default)}") from None
            return node.declare_parameter(name, fixed, descriptor, ignore_override=True).value
    except InvalidParameterValueException:
        bounds = (f"{float_range[0]:g}..{float_range[1]:g}" if float_range is not None
                  else f"{int_range[0]}..{int_range[1]}" if int_range is not None else "a valid value")
        raise ValueError(f"parameter {name} = {given!r}: expected {bounds}") from None
