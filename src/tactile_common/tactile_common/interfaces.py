"""Message types by name, written once for the ros2 CLI, the recorder and the replay."""

from __future__ import annotations

import importlib

#: Field types of .msg files that are not messages.
PRIMITIVES = frozenset(
    {
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
        'string',
        'wstring',
    }
)


class TypeNameError(ValueError):
    """A type name is malformed or names no installed interface."""


def import_type(type_name: str):
    """Class for 'pkg/msg/Name' or 'pkg/Name' (msg, srv or action)."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or parts[1] not in ('msg', 'srv', 'action'):
        raise TypeNameError(f"'{type_name}' is not a type name like pkg/msg/Name")
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        if hasattr(module, parts[2]):
            return getattr(module, parts[2])
        # srv/action parts travel as e.g. Tap_Goal: the Goal class nested in Tap
        interface, _, part = parts[2].rpartition('_')
        return getattr(getattr(module, interface), part)
    except (ImportError, AttributeError):
        raise TypeNameError(f"The passed type '{type_name}' is invalid or not installed") from None
