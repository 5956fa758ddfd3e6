"""parameter_table: a table declares, validates and types a node's parameters, live sets obey
the same rules as start-up, and the reference and defaults files are generated from it (and
are up to date)."""

import math
from pathlib import Path

import pytest
from isolation import domain
from tactile_common.parameter_table import (
    FromNode,
    declare_table,
    parameter,
    parameter_table,
    positive,
    rule,
)

ROOT = Path(__file__).resolve().parents[2]


@parameter_table
class Sample:
    """A table with one of each kind of row."""

    lo: float = parameter(0, 'lower edge', unit='m', live=True, value_range=(-1.0, 1.0))
    hi: float = parameter(0.5, 'upper edge', unit='m', live=True, value_range=(-1.0, 1.0))
    mode: str = parameter('a', 'a mode', live=True, choices=('a', 'b'))
    count: int = parameter(3, 'a count', validate=positive)
    gains: list[float] = parameter([1.0, 2.0, 3.0], 'three gains', length=3)
    offset_x: float = parameter(0.0, 'a dotted name', name='offset.x')
    topic: str = parameter(FromNode(lambda node: node.resolve_topic_name('t'), 'ns/t'), 'topic')

    @rule
    def ordered(self):
        """lo < hi"""
        if not self.lo < self.hi:
            raise ValueError(f'need lo < hi, got {self.lo}, {self.hi}')


@pytest.fixture
def context():
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain(31))
    yield context
    context.try_shutdown()


@pytest.fixture
def make(context):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    made = []

    def make(table=Sample, overrides=(), name='table_test', **options):
        node = Node(
            name,
            context=context,
            namespace='/ns',
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides],
        )
        made.append(node)
        return node, declare_table(node, table, **options)

    yield make
    for node in made:
        node.destroy_node()


def set_values(node, **values):
    from rclpy.parameter import Parameter

    names = {'offset_x': 'offset.x'}
    return node.set_parameters_atomically(
        [Parameter(names.get(k, k), value=v) for k, v in values.items()]
    )


def test_the_typed_object_holds_the_values_in_force(make):
    node, params = make(overrides=[('offset.x', 2.5), ('count', 4)])
    assert params.lo == 0.0 and isinstance(params.lo, float)  # an int default made a double
    assert (params.count, params.offset_x, params.gains) == (4, 2.5, [1.0, 2.0, 3.0])
    assert params.topic == '/ns/t'  # a default from the node: its namespace
    assert node.get_parameter('lo').type_ == node.get_parameter('hi').type_


def test_describe_shows_the_description_unit_range_and_read_only(make):
    node, _ = make()
    lo = node.describe_parameter('lo')
    assert lo.description == 'lower edge [m]' and not lo.read_only
    assert (lo.floating_point_range[0].from_value, lo.floating_point_range[0].to_value) == (
        -1.0,
        1.0,
    )
    count = node.describe_parameter('count')
    assert count.read_only and count.description == 'a count [read-only: fixed at start]'
    assert node.describe_parameter('mode').additional_constraints == 'one of: a, b'
    assert node.describe_parameter('gains').description.startswith('three gains (3 values)')


def test_a_live_set_is_checked_by_the_start_rules_and_applied_to_the_object(make):
    seen = []
    node, params = make(on_change={'hi': seen.append})
    assert set_values(node, hi=0.8).successful and params.hi == 0.8 and seen == [0.8]
    out = set_values(node, hi=1.5)  # outside the range: the reason names it
    assert not out.successful and 'Min: -1.0, Max: 1.0' in out.reason and params.hi == 0.8
    crossed = set_values(node, lo=0.9)
    assert not crossed.successful
    assert crossed.reason == 'lo: ordered: need lo < hi, got 0.9, 0.8 (kept the old value)'
    assert params.lo == 0.0 and node.get_parameter('lo').value == 0.0
    both = set_values(node, lo=0.9, hi=0.95)  # checked against each other's pending values
    assert both.successful and (params.lo, params.hi) == (0.9, 0.95)
    choice = set_values(node, mode='c')
    assert not choice.successful and 'one of a, b' in choice.reason and params.mode == 'a'
    read_only = set_values(node, count=5)
    assert not read_only.successful and 'read-only' in read_only.reason and params.count == 3
    assert seen == [0.8, 0.95]


@pytest.mark.parametrize(
    'overrides,message',
    [
        ([('lo', 0.7)], '^ordered: need lo < hi'),
        ([('count', 0)], '^parameter count: must be > 0'),
        ([('gains', [1.0])], '^parameter gains: must have 3 values, got 1'),
        ([('hi', 3.0)], '^parameter hi: .*out of range'),
        ([('mode', 'z')], '^parameter mode: must be one of a, b'),
    ],
)
def test_a_bad_start_value_names_the_parameter_or_rule(make, overrides, message):
    with pytest.raises(ValueError, match=message):
        make(overrides=overrides)


def test_on_change_only_for_live_parameters_of_the_table(make):
    with pytest.raises(ValueError, match='count: read-only'):
        make(on_change={'count': print})
    with pytest.raises(ValueError, match="'nope'"):
        make(on_change={'nope': print})


@pytest.mark.parametrize(
    'kind,default,message',
    [
        (dict, {}, 'unsupported type'),
        (int, 1.5, 'is not int'),
        (int, True, 'is not int'),
        (list[str], [], 'non-empty list of str'),
    ],
)
def test_a_wrong_table_fails_at_import(kind, default, message):
    table = type('Bad', (), {'__annotations__': {'x': kind}, 'x': parameter(default, 'x')})
    with pytest.raises(TypeError, match=message):
        parameter_table(table)


# --- generated files -------------------------------------------------------------------


def test_the_checked_in_reference_and_defaults_are_what_the_tables_generate():
    from tactile_common.parameter_docs import generate, stale

    assert stale(ROOT, generate()) == [], 'run: ros2 run tactile_common parameter_docs'


def test_a_stale_file_is_found_and_rewritten(tmp_path, capsys):
    from tactile_common.parameter_docs import main

    assert main(['--check', '--root', str(tmp_path)]) == 1  # nothing there yet
    (tmp_path / 'docs').mkdir()
    (tmp_path / 'tactile_ws/params').mkdir(parents=True)
    assert main(['--root', str(tmp_path)]) == 0
    assert main(['--check', '--root', str(tmp_path)]) == 0
    defaults = tmp_path / 'tactile_ws/params/camera.defaults.yaml'
    defaults.write_text(defaults.read_text().replace('width: 640', 'width: 320'))
    capsys.readouterr()
    assert main(['--check', '--root', str(tmp_path)]) == 1
    assert capsys.readouterr().err.splitlines() == [
        'stale: tactile_ws/params/camera.defaults.yaml (run ros2 run tactile_common '
        'parameter_docs)'
    ]


def test_each_defaults_file_loads_through_rcl_as_the_tables_defaults():
    """The ROS parameter-file parser (rcl's, as --params-file) reads every generated file; a
    node of that name then starts with exactly the table's defaults, and describe shows the
    table's description, range and read-only flag."""
    import rclpy
    from rclpy.node import Node
    from tactile_common.parameter_docs import TABLES

    for entry in TABLES:
        table = entry.load()
        path = ROOT / f'tactile_ws/params/{entry.node}.defaults.yaml'
        context = rclpy.Context()
        rclpy.init(
            args=['x', '--ros-args', '--params-file', str(path)],
            context=context,
            domain_id=domain(31),
        )
        node = Node(entry.node, context=context)
        try:
            params = declare_table(node, table)
            fixed = {r.name for r in table.ROWS if not isinstance(r.spec.default, FromNode)}
            assert set(node._parameter_overrides) == fixed  # what rcl read from the file
            for row in table.ROWS:
                default = row.spec.default
                if isinstance(default, FromNode):
                    default = default.make(node)
                value = getattr(params, row.attr)
                assert type(value) is type(default), row.name
                same = isinstance(value, float) and math.isnan(value) and math.isnan(default)
                assert same or value == default, row.name
                described = node.describe_parameter(row.name)
                assert described.description.startswith(row.description()), row.name
                assert described.read_only is not row.spec.live, row.name
                ranges = [*described.floating_point_range, *described.integer_range]
                shown_range = [(r.from_value, r.to_value) for r in ranges]
                assert shown_range == ([row.spec.value_range] if row.spec.value_range else [])
        finally:
            node.destroy_node()
            context.try_shutdown()


def test_a_default_from_the_node_of_the_wrong_type_is_refused(make):
    @parameter_table
    class Wrong:
        topic: str = parameter(FromNode(lambda node: 3, 'three'), 'a topic')

    with pytest.raises(TypeError, match='Wrong.topic: default 3 is not str'):
        make(Wrong)


def test_the_converted_nodes_constructors_fit_one_screen():
    """Issue 25: a node whose parameters come from a table has an __init__ of <= 60 lines."""
    import ast
    import importlib

    from tactile_common.parameter_docs import TABLES

    for entry in TABLES:
        module = importlib.import_module(entry.table.split(':')[0])
        tree = ast.parse(Path(module.__file__).read_text())
        nodes = [
            c
            for c in tree.body
            if isinstance(c, ast.ClassDef) and any(getattr(b, 'id', '') == 'Node' for b in c.bases)
        ]
        assert nodes, entry
        for node in nodes:
            (init,) = [f for f in node.body if getattr(f, 'name', '') == '__init__']
            assert init.end_lineno - init.lineno + 1 <= 60, f'{node.name}.__init__'
