"""Fill any generated message with random values, so round trips test every field."""

import random

from rosidl_parser.definition import (
    AbstractNestedType,
    AbstractString,
    Array,
    BasicType,
    BoundedSequence,
    NamespacedType,
)

INTEGER_RANGES = {
    'int8': (-128, 127),
    'uint8': (0, 255),
    'int16': (-(2**15), 2**15 - 1),
    'uint16': (0, 2**16 - 1),
    'int32': (-(2**31), 2**31 - 1),
    'uint32': (0, 2**32 - 1),
    'int64': (-(2**63), 2**63 - 1),
    'uint64': (0, 2**64 - 1),
    'byte': (0, 255),
    'char': (0, 255),
    'octet': (0, 255),
}


def _class_of(namespaced: NamespacedType):
    module = __import__('.'.join(namespaced.namespaces), fromlist=[namespaced.name])
    return getattr(module, namespaced.name)


def random_value(slot_type, rng: random.Random):
    if isinstance(slot_type, AbstractNestedType):
        if isinstance(slot_type, Array):
            count = slot_type.size
        elif isinstance(slot_type, BoundedSequence):
            count = rng.randint(0, slot_type.maximum_size)
        else:
            count = rng.randint(1, 6)
        return [random_value(slot_type.value_type, rng) for _ in range(count)]
    if isinstance(slot_type, AbstractString):
        return ''.join(rng.choice('abcxyz_ 019') for _ in range(rng.randint(0, 12)))
    if isinstance(slot_type, NamespacedType):
        return fill(_class_of(slot_type)(), rng)
    assert isinstance(slot_type, BasicType), slot_type
    name = slot_type.typename
    if name == 'boolean':
        return rng.random() < 0.5
    if name in ('float', 'double'):
        value = rng.uniform(-1e3, 1e3)
        # float32 fields keep only what float32 can hold
        return float(__import__('numpy').float32(value)) if name == 'float' else value
    if name in ('octet', 'byte'):
        return bytes([rng.randint(0, 255)])
    low, high = INTEGER_RANGES[name]
    return rng.randint(low, high)


def fill(msg, rng: random.Random):
    for (name, _), slot_type in zip(
        msg.get_fields_and_field_types().items(), msg.SLOT_TYPES, strict=True
    ):
        setattr(msg, name, random_value(slot_type, rng))
    return msg
