"""Messages as the YAML-like text `ros2 topic echo` prints, and back to values.

ROS-free: works on any generated rosidl message instance through
``get_fields_and_field_types()``, so nested messages and arrays of any type
print without per-type code.
"""

from __future__ import annotations

import array

import numpy as np
import yaml


def message_to_dict(msg, truncate_length: int | None = None, no_arr: bool = False):
    """Nested plain-Python view of a message, in field order."""
    fields = {}
    for name, field_type in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if field_type in ('octet', 'byte') and isinstance(value, bytes) and len(value) == 1:
            value = value[
                0
            ]  # a single byte field (e.g. DiagnosticStatus.level) prints as a number
        fields[name] = _value(value, truncate_length, no_arr)
    return fields


def _value(value, truncate_length, no_arr):
    if hasattr(value, 'get_fields_and_field_types'):
        return message_to_dict(value, truncate_length, no_arr)
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    elif isinstance(value, (array.array, np.ndarray)):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        if no_arr:
            return f'<sequence length: {len(value)}>'
        items = [_value(v, truncate_length, no_arr) for v in value[:truncate_length]]
        if truncate_length is not None and len(value) > truncate_length:
            items.append('...')
        return items
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str) and truncate_length is not None and len(value) > truncate_length:
        return value[:truncate_length] + '...'
    return value


def message_to_yaml(msg, truncate_length: int | None = 128, no_arr: bool = False) -> str:
    """The block `ros2 topic echo` prints for one message (without the '---')."""
    return yaml.safe_dump(
        message_to_dict(msg, truncate_length, no_arr),
        default_flow_style=False,
        sort_keys=False,
        width=10_000,
        allow_unicode=True,
    )


def field_value(msg, dotted: str):
    """Follow ``a.b.c`` into a message; KeyError names the missing part."""
    value = msg
    for part in dotted.split('.'):
        if (
            not hasattr(value, 'get_fields_and_field_types')
            or part not in value.get_fields_and_field_types()
        ):
            raise KeyError(f"'{part}' is not a field of {type(value).__name__}")
        value = getattr(value, part)
    return value


def value_to_yaml(value, truncate_length: int | None = 128, no_arr: bool = False) -> str:
    """Text for one field, as `ros2 topic echo --field` prints it."""
    plain = _value(value, truncate_length, no_arr)
    if isinstance(plain, (dict, list)):
        return yaml.safe_dump(plain, default_flow_style=False, sort_keys=False, width=10_000)
    return yaml.safe_dump(plain, default_flow_style=False).removesuffix('...\n')
