"""One parameter table per node: declaration, validation, a typed object and the docs from it.

A node's table is a class decorated with ``@parameter_table``: one field per parameter,
its Python type the parameter's type, ``parameter(default, description, ...)`` the rest
(unit, live or read-only, range, choices, length, a named validator), and methods decorated
``@rule`` for checks across parameters. ``declare_table(node, Table)`` declares every
parameter through ``node_support.declare`` (so the ParameterDescriptor holds the description
and range, and a live ``ros2 param set`` is checked by the same rules as start-up) and returns
an instance of the table holding the values in force; a live parameter's new value is written
into it after a successful set. ``render_markdown`` and ``render_defaults`` write the
reference (docs/parameters.md) and a commented defaults file from the same tables
(``parameter_docs``).
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
import typing
from dataclasses import dataclass, field

import yaml

from .node_support import declare, pending_value

_SPEC = 'tactile_parameter'
_RULE = '_tactile_rule'

#: ROS parameter type names of the Python types a table field may have.
ROS_TYPES = {
    bool: 'bool',
    int: 'integer',
    float: 'double',
    str: 'string',
    list[bool]: 'bool[]',
    list[int]: 'integer[]',
    list[float]: 'double[]',
    list[str]: 'string[]',
}


@dataclass(frozen=True)
class FromNode:
    """A default that depends on the node (a topic name in its namespace): ``make(node)``
    gives it; ``shown`` is how the reference writes it."""

    make: typing.Callable
    shown: str


@dataclass(frozen=True)
class Spec:
    """One row of a table; ``name`` is the ROS name (the field's unless given, e.g. dotted)."""

    default: object
    description: str
    unit: str = ''
    live: bool = False
    value_range: tuple | None = None
    choices: tuple | None = None
    length: int | None = None
    validate: typing.Callable | None = None
    name: str = ''


def parameter(default, description: str, **options):
    """A table field: ``default`` (or a ``FromNode``), a description, and Spec's options:
    ``unit``, ``live`` (settable at run time; else read-only), ``value_range`` ((low, high)
    inclusive), ``choices``, ``length`` (a list's fixed size), ``validate`` (a named function
    raising ValueError with the reason; its docstring's first paragraph is what the
    reference shows) and ``name`` (the ROS name, where the field's cannot be it)."""
    return field(metadata={_SPEC: Spec(default, description, **options)})


def rule(method):
    """Mark a table method as a check across parameters: it raises ValueError with the reason.

    Run at start and, with the values as they will be, before every live set."""
    setattr(method, _RULE, True)
    return method


@dataclass(frozen=True)
class Row:
    """A table field as the declaration and the reference see it."""

    attr: str
    name: str
    kind: object
    spec: Spec

    @property
    def ros_type(self) -> str:
        return ROS_TYPES[self.kind]

    def description(self) -> str:
        """The ParameterDescriptor's description: the table's, its unit and its length."""
        text = self.spec.description
        if self.spec.length is not None:
            text += f' ({self.spec.length} values)'
        return text + (f' [{self.spec.unit}]' if self.spec.unit else '')


def parameter_table(cls):
    """Make ``cls`` a parameter table: a keyword-only dataclass whose fields are parameters.

    Checks at import that every field has a supported type and a default of that type."""
    cls = dataclass(kw_only=True)(cls)
    hints = typing.get_type_hints(cls)
    rows = []
    for item in dataclasses.fields(cls):
        spec = item.metadata.get(_SPEC)
        if spec is None:
            raise TypeError(f'{cls.__name__}.{item.name}: not declared with parameter()')
        kind = hints[item.name]
        if kind not in ROS_TYPES:
            raise TypeError(f'{cls.__name__}.{item.name}: unsupported type {kind}')
        if kind is float and isinstance(spec.default, int) and not isinstance(spec.default, bool):
            spec = dataclasses.replace(spec, default=float(spec.default))
        if not isinstance(spec.default, FromNode):
            _check_type(f'{cls.__name__}.{item.name}', kind, spec.default)
        rows.append(Row(item.name, spec.name or item.name, kind, spec))
    cls.ROWS = tuple(rows)
    cls.RULES = tuple(  # in name order
        getattr(cls, name) for name in dir(cls) if getattr(getattr(cls, name), _RULE, False)
    )
    return cls


def _check_type(where: str, kind, value) -> None:
    origin = typing.get_origin(kind)
    if origin is list:
        (item,) = typing.get_args(kind)
        ok = isinstance(value, list) and value and all(_is(item, v) for v in value)
        if not ok:  # rclpy cannot tell an empty list's type
            raise TypeError(f'{where}: default must be a non-empty list of {item.__name__}')
    elif not _is(kind, value):
        raise TypeError(f'{where}: default {value!r} is not {kind.__name__}')


def _is(kind, value) -> bool:
    return isinstance(value, kind) and (kind is bool or not isinstance(value, bool))


def declare_table(node, table, on_change: dict | None = None):
    """Declare every parameter of ``table`` on ``node``; return the table's typed object.

    A live parameter's set value is written into the object, then ``on_change[name](value)``
    runs where given (for what the node must redo, e.g. a timer). A bad start value raises
    ValueError naming the parameter or the rule (``spin_node`` exits 2); a bad live set is
    refused with the reason and the old value kept.
    """
    hooks = dict(on_change or {})
    made = {}
    values = {}
    for row in table.ROWS:
        spec = row.spec
        hook = hooks.pop(row.name, None)
        if hook is not None and not spec.live:
            raise ValueError(f'parameter {row.name}: read-only, so on_change has no use')
        default = spec.default
        if isinstance(default, FromNode):
            default = default.make(node)
            _check_type(f'{table.__name__}.{row.attr}', row.kind, default)
        values[row.attr] = declare(
            node,
            row.name,
            default,
            row.description(),
            not spec.live,
            value_range=spec.value_range,
            choices=spec.choices,
            validate=_validator(node, table, row, made),
            on_change=_applier(row.attr, hook, made) if spec.live else None,
        )
    if hooks:
        raise ValueError(f'on_change for parameters {sorted(hooks)} not in {table.__name__}')
    params = table(**values)
    _check_rules(params)
    made['params'] = params
    return params


def _validator(node, table, row: Row, made: dict):
    """The checks of one parameter: its length, its own validator and, on a live set, the
    table's rules over the values as they will be (at start those run once all are known)."""
    spec = row.spec
    checks = []
    if spec.length is not None:

        def check_length(value):
            if len(value) != spec.length:
                raise ValueError(f'must have {spec.length} values, got {len(value)}')

        checks.append(check_length)
    if spec.validate is not None:
        checks.append(spec.validate)
    if spec.live and table.RULES:

        def check_rules(value):
            if 'params' in made:
                pending = {r.attr: pending_value(node, r.name) for r in table.ROWS if r.spec.live}
                _check_rules(dataclasses.replace(made['params'], **pending))

        checks.append(check_rules)
    if not checks:
        return None

    def validate(value):
        for check in checks:
            check(value)

    return validate


def _check_rules(params) -> None:
    for check in params.RULES:
        try:
            check(params)
        except ValueError as error:
            raise ValueError(f'{check.__name__}: {error}') from error


def _applier(attr: str, hook, made: dict):
    def apply(value):
        setattr(made['params'], attr, value)
        if hook is not None:
            hook(value)

    return apply


def positive(value) -> None:
    """> 0"""
    if not value > 0:
        raise ValueError(f'must be > 0, got {value}')


# --- the reference and the defaults files --------------------------------------------------


def shown(value) -> str:
    """A value as YAML writes it (``.nan``, ``'0'`` for a string that looks like a number)."""
    if isinstance(value, FromNode):
        return value.shown
    if isinstance(value, float) and math.isnan(value):
        return '.nan'
    text = yaml.safe_dump(value, default_flow_style=True, width=1000).strip()
    return text.removesuffix('\n...').removesuffix('...').strip()


def limits(row: Row) -> str:
    """Range, choices, length and named validator of a row, in words."""
    spec = row.spec
    parts = []
    if spec.value_range is not None:
        parts.append(f'{spec.value_range[0]} to {spec.value_range[1]}')
    if spec.choices is not None:
        parts.append('one of ' + ', '.join(map(str, spec.choices)))
    if spec.length is not None:
        parts.append(f'{spec.length} values')
    if spec.validate is not None:
        parts.append(_summary(spec.validate))
    return '; '.join(parts)


def _summary(function) -> str:
    """A validator's docstring up to its first blank line, as one line (else its name)."""
    text = (function.__doc__ or function.__name__).strip().split('\n\n')[0]
    return ' '.join(text.split())


def _default_cell(default) -> str:
    return default.shown if isinstance(default, FromNode) else f'`{shown(default)}`'


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def render_markdown(node: str, where: str, table) -> str:
    """One node's section of docs/parameters.md."""
    lines = [
        f'## `{node}` ({where}, table `{table.__name__}`)',
        '',
        '| name | type | default | unit | range | live | description |',
        '|---|---|---|---|---|---|---|',
    ]
    for row in table.ROWS:
        cells = [
            f'`{row.name}`',
            row.ros_type,
            _default_cell(row.spec.default),
            row.spec.unit,
            limits(row),
            'live' if row.spec.live else 'read-only',
            row.spec.description,
        ]
        lines.append('| ' + ' | '.join(_cell(c) for c in cells) + ' |')
    if table.RULES:
        lines += ['', 'Rules across parameters (checked at start and before every live set):']
        lines += [f'- `{check.__name__}`: {_summary(check)}' for check in table.RULES]
    return '\n'.join(lines) + '\n'


def render_defaults(node: str, where: str, table, command: str) -> str:
    """A commented ROS parameter file of one node's defaults (valid for ``--params-file``).

    A default that depends on the node (``FromNode``) is written commented out, so the file
    never pins it."""
    lines = [
        f'# Defaults of the {node} node ({where}): generated by `{command}`',
        f'# from its parameter table {table.__name__}; do not edit. Copy what you change into',
        '# tactile_ws/params/graph.yaml or a --params file; docs/parameters.md has the table.',
        f'{node}:',
        '  ros__parameters:',
    ]
    for row in table.ROWS:
        spec = row.spec
        state = 'live' if spec.live else 'read-only'
        extra = '; '.join(p for p in (spec.unit, limits(row), state) if p)
        lines += textwrap.wrap(
            f'{spec.description} ({extra})',
            width=99,
            initial_indent='    # ',
            subsequent_indent='    #   ',
            break_on_hyphens=False,
        )
        if isinstance(spec.default, FromNode):
            lines.append(f'    # {row.name}: {spec.default.shown}')
        else:
            lines.append(f'    {row.name}: {shown(spec.default)}')
    return '\n'.join(lines) + '\n'
