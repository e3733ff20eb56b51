"""Render ROS messages the way `ros2 topic echo` does (YAML-like), without rosidl_runtime_py.

rosidl_runtime_py (which ros2cli uses for this) is not available as a PyPI wheel, so the few lines that
walk a message's declared fields are written here. No rclpy import: works on any generated message object.
"""
import importlib
import math

DEFAULT_TRUNCATE = 128  # ros2 topic echo truncates arrays and strings at 128 elements by default


def import_type(type_name: str):
    """'pkg/msg/Name' (or 'pkg/srv/Name') -> the generated class; ValueError with the reason if absent."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ValueError(f"type '{type_name}' is not of the form package/msg/Name")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"type '{type_name}' cannot be imported here ({exc})") from None


def _scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, (bytes, bytearray)):
        return repr(value)
    if isinstance(value, str):
        return "''" if value == "" else ("'" + value.replace("'", "''") + "'")
    return str(value)


def _is_message(value) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def _is_sequence(value) -> bool:
    return not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and not _is_message(value)


def format_message(msg, truncate: int = DEFAULT_TRUNCATE, indent: int = 0) -> str:
    """Lines of 'field: value', nested messages indented by two spaces, sequences as '- item' lists."""
    pad = " " * indent
    lines = []
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if _is_message(value):
            lines.append(f"{pad}{field}:")
            lines.append(format_message(value, truncate, indent + 2))
        elif _is_sequence(value):
            items = list(value)
            if not items:
                lines.append(f"{pad}{field}: []")
                continue
            lines.append(f"{pad}{field}:")
            shown = items if truncate <= 0 else items[:truncate]
            for item in shown:
                if _is_message(item):
                    body = format_message(item, truncate, indent + 2).lstrip()
                    lines.append(f"{pad}- {body}")
                else:
                    lines.append(f"{pad}- {_scalar(item.item() if hasattr(item, 'item') else item)}")
            if len(shown) < len(items):
                lines.append(f"{pad}- '...'")
        else:
            if isinstance(value, str) and 0 < truncate < len(value):
                value = value[:truncate] + "..."
            name = constant_name(msg, field, value)
            lines.append(f"{pad}{field}: {_scalar(value)}" + (f" ({name})" if name else ""))
    return "\n".join(lines)


def constant_name(msg, field: str, value) -> str | None:
    """The message's own name for an integer field's value, lower case (``mode`` 2 -> 'tracking' from
    ``MODE_TRACKING = 2``); constants are matched by the field name or its last word as prefix."""
    if isinstance(value, bool) or not isinstance(value, int):
        return None
    cls = type(msg)
    for prefix in dict.fromkeys((field.upper() + "_", field.rsplit("_", 1)[-1].upper() + "_")):
        names = [n for n in dir(cls) if n.startswith(prefix) and n.isupper() and getattr(cls, n) == value
                 and isinstance(getattr(cls, n), int) and not isinstance(getattr(cls, n), bool)]
        if len(names) == 1:
            return names[0][len(prefix):].lower()
    return None
