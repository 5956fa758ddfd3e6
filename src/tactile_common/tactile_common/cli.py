"""The project's minimal ``ros2`` command line, for machines without ros2cli.

The PyPI ROS 2 wheels ship no ros2cli, so ``tactile_ws/env.sh`` puts this on
PATH as ``ros2`` when no real one exists. It implements the verbs users of
this graph rely on, with ros2cli's syntax and output shape:

  ros2 run PKG EXE [args...]
  ros2 topic list [-t]
  ros2 topic echo TOPIC [--once] [--field F] [--no-arr] [--truncate-length N]
  ros2 topic hz TOPIC [--window N]
  ros2 topic info TOPIC [-v]
  ros2 node list
  ros2 param list NODE | get NODE NAME | describe NODE NAME... | set NODE NAME VALUE
  ros2 interface show TYPE

``node list``, ``topic list``, ``topic info`` and the ``param`` verbs wait until
discovery has settled rather than for a fixed time: see ``GraphClient.settle``
and the ``ros2`` section of docs/tactile_common.md for why a fixed wait misses nodes.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import os
import statistics
import sys
import tempfile
import time

from tactile_common.interfaces import PRIMITIVES, TypeNameError, import_type
from tactile_common.qos import matching_qos as _matching_qos

VERBS = {
    'run': 'run an executable of a package: run PKG EXE [args...]',
    'topic': 'list | echo TOPIC | hz TOPIC | info TOPIC',
    'node': 'list',
    'param': 'list NODE | get NODE NAME | describe NODE NAME... | set NODE NAME VALUE',
    'interface': 'show TYPE',
}


class CliError(Exception):
    """A user-facing failure; printed without a traceback, exit code 1."""


def _usage_text() -> str:
    lines = [
        'This is the minimal built-in ros2 CLI of the tactile workspace (ros2cli is not '
        'installed).',
        'Verbs it has:',
    ]
    lines += [f'  {verb:10s} {text}' for verb, text in VERBS.items()]
    lines.append('A full ROS 2 Jazzy install provides the real ros2 with every verb.')
    return '\n'.join(lines)


# ----------------------------------------------------------------------------- types


def interface_text(type_name: str, indent: str = '') -> str:
    """The definition file of a type, nested message types expanded and tab-indented."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        raise CliError(f"'{type_name}' is not a type name like pkg/msg/Name")
    package, kind, name = parts
    try:
        share = get_package_share_directory(package)
    except PackageNotFoundError:
        raise CliError(f"Unknown package '{package}'") from None
    path = os.path.join(share, kind, f'{name}.{kind}')
    if not os.path.isfile(path):
        raise CliError(f"Could not find the interface '{type_name}' ({path} does not exist)")
    out = []
    with open(path, encoding='utf-8') as handle:
        for line in handle.read().splitlines():
            out.append(indent + line)
            nested = _nested_type(line, package)
            if nested:
                out.append(interface_text(nested, indent + '\t'))
    return '\n'.join(out)


def _nested_type(line: str, package: str) -> str | None:
    """The message type a field line refers to; None for primitives, constants, '---' and
    comments."""
    code = line.split('#', 1)[0]
    words = code.split()
    if len(words) < 2 or '=' in code:
        return None
    field_type = words[0].split('[', 1)[0].split('<=', 1)[0]
    if field_type in PRIMITIVES:
        return None
    if field_type == 'Header':
        return 'std_msgs/msg/Header'
    pkg, _, name = field_type.rpartition('/')
    return f'{pkg or package}/msg/{name}'


# ----------------------------------------------------------------------------- graph

# The longest a verb waits for discovery (--spin-time). A remote participant that answered
# this process's first announcement too early is only heard at its next periodic
# announcement (PERIODIC_ANNOUNCEMENT_S, Fast DDS's default), so the bound must exceed that.
PERIODIC_ANNOUNCEMENT_S = 3.0
DISCOVERY_BOUND_S = 6.0
# The graph counts as settled once nothing has changed for this long, with every
# participant on this host heard from (a participant's node names follow it in ~0.1 s).
SETTLE_S = 0.5
_DISCOVERY_TOPIC = 'ros_discovery_info'  # one writer per ROS participant (rmw_dds_common)

# Fast DDS starts a participant's first announcement before it listens, so the immediate
# answer of every participant already running is often lost, and the newcomer hears of it
# only at its next periodic announcement (up to 3 s later). The CLI's own participant
# therefore declares a short lease and leaves a gap after its first announcement: a
# participant whose answer was lost drops it when the lease runs out, and the second
# announcement, SECOND_ANNOUNCEMENT_S after the first, is news to it and answered again.
LEASE_S = 0.6
ANNOUNCE_EVERY_S = 0.15
SECOND_ANNOUNCEMENT_S = 0.8
_QUICK_DISCOVERY_XML = f"""<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="tactile_ros2_cli" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseDuration><sec>0</sec><nanosec>{int(LEASE_S * 1e9)}</nanosec></leaseDuration>
            <leaseAnnouncement>
              <sec>0</sec><nanosec>{int(ANNOUNCE_EVERY_S * 1e9)}</nanosec>
            </leaseAnnouncement>
            <initialAnnouncements>
              <count>2</count>
              <period><sec>0</sec><nanosec>{int(SECOND_ANNOUNCEMENT_S * 1e9)}</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
_PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def use_quick_discovery() -> bool:
    """Make the quick-discovery profile above the default of this process's DDS participants
    (call before the first one exists). Not where the user chose a Fast DDS profile of their
    own or another RMW. Returns whether it is in use."""
    from tactile_common.atomic_file import write_atomically

    if not os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp').startswith('rmw_fastrtps'):
        return False
    if any(os.environ.get(variable) for variable in _PROFILE_VARIABLES):
        return False
    digest = hashlib.sha256(_QUICK_DISCOVERY_XML.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(), f'tactile-ros2-cli-{os.getuid()}-{digest}.xml')
    try:
        with open(path, encoding='utf-8') as handle:
            current = handle.read() == _QUICK_DISCOVERY_XML
    except OSError:
        current = False
    if not current:
        write_atomically(path, _QUICK_DISCOVERY_XML)
    os.environ[_PROFILE_VARIABLES[0]] = path
    return True


def discovery_ports(domain_id: int) -> list[int]:
    """The metatraffic unicast UDP port of each possible participant of a domain (RTPS 9.6.1.1:
    7400 + 250 * domain + 10 + 2 * participant id, up to where the next domain's ports start)."""
    base = 7400 + 250 * domain_id + 10
    return [port for port in range(base, base + 240, 2) if port <= 65535]


def bound_udp_ports(table: str = '/proc/net/udp') -> set[int] | None:
    """The local ports of this network namespace's IPv4 UDP sockets; None where the kernel
    table cannot be read (not Linux)."""
    try:
        with open(table, encoding='ascii') as handle:
            rows = handle.read().splitlines()[1:]
    except OSError:
        return None
    return {int(row.split()[1].rsplit(':', 1)[1], 16) for row in rows if row.strip()}


def local_participant_count(domain_id: int) -> int | None:
    """How many DDS participants of ``domain_id`` (this process's included) hold their discovery
    port on this host; None where that cannot be known."""
    bound = bound_udp_ports()
    if bound is None:
        return None
    return sum(port in bound for port in discovery_ports(domain_id))


class GraphClient:
    """A short-lived node in its own context for graph queries and subscriptions."""

    def __init__(self, quick_discovery: bool = False):
        """``quick_discovery``: use the profile of ``use_quick_discovery`` (only for a process of
        its own, like the CLI's: it becomes the default of every later participant there)."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        quick = quick_discovery and use_quick_discovery()
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(
            f'_ros2cli_{os.getpid()}', context=self.context, start_parameter_services=False
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        # With the quick profile, participants that lost the first announcement's answer
        # know this one again shortly after its second announcement.
        now = time.monotonic()
        self.stable_from = now + (SECOND_ANNOUNCEMENT_S + 0.2 if quick else 0.0)
        # Participants on other hosts hold no port in this host's table, so they are not
        # counted; where there may be some, wait until each has answered an announcement it
        # took as news (with the quick profile the second, else its own next periodic one).
        other_hosts = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') != 'LOCALHOST' or bool(
            os.environ.get('ROS_STATIC_PEERS')
        )
        if not other_hosts:
            self.other_hosts_heard_at = now
        elif quick:
            self.other_hosts_heard_at = self.stable_from
        else:
            self.other_hosts_heard_at = now + PERIODIC_ANNOUNCEMENT_S + 0.2

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and self.context.ok():
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))

    def spin_until(self, predicate, timeout: float):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.context.ok():
            value = predicate()
            if value:
                return value
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def participant_count(self) -> int:
        """ROS participants discovered so far, this one included (one discovery writer each)."""
        infos = self.node.get_publishers_info_by_topic(_DISCOVERY_TOPIC, no_mangle=True)
        return len({bytes(info.endpoint_gid[:12]) for info in infos})

    def settle(self, timeout: float, snapshot, ready=None, settle: float = SETTLE_S) -> bool:
        """Spin until discovery has settled: every participant bound on this host has been heard
        from, ``ready()`` (if given) holds, and ``snapshot()`` has not changed for ``settle``
        seconds. Returns False if ``timeout`` seconds pass first."""
        domain_id = self.context.get_domain_id()
        deadline = time.monotonic() + timeout
        last, changed_at = None, time.monotonic()
        while self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            heard = self.participant_count()
            expected = local_participant_count(domain_id)
            state = (heard, snapshot())
            if state != last:
                last, changed_at = state, now
            complete = (
                (expected is None or heard >= expected)
                and now >= self.other_hosts_heard_at
                and (ready is None or ready())
            )
            if complete and now - changed_at >= settle:
                return True
            if now >= deadline:
                return False
        return False

    def warn_unsettled(self, seconds: float) -> None:
        """Say on stderr that the answer may be incomplete (after ``settle`` returned False)."""
        heard = self.participant_count()
        expected = local_participant_count(self.context.get_domain_id())
        detail = (
            f' ({heard - 1} of the {expected - 1} other participants on this host answered)'
            if expected is not None and expected > heard
            else ''
        )
        print(
            f'warning: discovery had not settled after {seconds:g} s{detail}; '
            'the answer may be incomplete (raise --spin-time)',
            file=sys.stderr,
        )

    def node_services(self, full_name: str) -> list[str]:
        """Service names a node offers, as far as discovery knows; [] for an unknown node."""
        from rclpy.node import NodeNameNonExistentError

        namespace, _, name = full_name.rpartition('/')
        try:
            services = self.node.get_service_names_and_types_by_node(name, namespace or '/')
        except NodeNameNonExistentError:
            return []
        return [service for service, _types in services]

    def wait_for_node_service(self, full_name: str, service: str, timeout: float) -> None:
        """Spin until ``full_name`` offers ``service`` and every participant knows this one
        for good (``stable_from``); CliError naming the node after ``timeout`` seconds."""
        if not self.spin_until(
            lambda: (
                service in self.node_services(full_name) and time.monotonic() >= self.stable_from
            ),
            timeout,
        ):
            present = full_name in self.node_names()
            raise CliError(
                f"Node '{full_name}' "
                + (f"offers no service '{service}'" if present else 'not found')
                + f' after {timeout:g} s of discovery (is it running, with '
                f'ROS_DOMAIN_ID={self.context.get_domain_id()}?)'
            )

    def topic_types(self, topic: str) -> list[str]:
        return dict(self.node.get_topic_names_and_types()).get(topic, [])

    def wait_for_topic_type(self, topic: str, timeout: float = 5.0) -> str:
        types = self.spin_until(lambda: self.topic_types(topic), timeout)
        if not types:
            raise CliError(
                f"Could not determine the type for the passed topic '{topic}' "
                f'(no publisher or subscriber seen within {timeout:.0f} s)'
            )
        return types[0]

    def node_names(self) -> list[str]:
        names = []
        for name, namespace in self.node.get_node_names_and_namespaces():
            if name.startswith('_ros2cli_'):
                continue
            names.append(namespace.rstrip('/') + '/' + name)
        return sorted(names)

    def call(self, srv_type, service: str, request, timeout: float = 5.0):
        client = self.node.create_client(srv_type, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise CliError(f"Service '{service}' is not available (is the node running?)")
        future = client.call_async(request)
        self.spin_until(future.done, timeout)
        if not future.done():
            raise CliError(f"No reply from '{service}' within {timeout:.0f} s")
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def _with_graph(quick_discovery: bool = False):
    """Run a verb with a GraphClient of its own, closed afterwards."""

    def decorate(function):
        def wrapper(args):
            graph = GraphClient(quick_discovery)
            try:
                return function(graph, args)
            finally:
                graph.close()

        return wrapper

    return decorate


def matching_qos(graph: GraphClient, topic: str):
    """A QoS that matches every publisher of ``topic`` now in the graph (like ros2cli)."""
    return _matching_qos(graph.node.get_publishers_info_by_topic(topic), depth=10)


# ----------------------------------------------------------------------------- verbs


def cmd_run(args) -> int:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(args.package)
    except PackageNotFoundError:
        raise CliError(f"Package '{args.package}' not found") from None
    exe_dir = os.path.join(prefix, 'lib', args.package)
    path = os.path.join(exe_dir, args.executable)
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        available = sorted(os.listdir(exe_dir)) if os.path.isdir(exe_dir) else []
        raise CliError(
            f"No executable '{args.executable}' in package '{args.package}'"
            + (f"; it has: {', '.join(available)}" if available else '')
        )
    sys.stdout.flush()
    os.execv(path, [path, *args.argv])  # replaces this process, as ros2run does


@_with_graph(quick_discovery=True)
def cmd_topic_list(graph, args) -> int:
    if not graph.settle(args.spin_time, lambda: sorted(graph.node.get_topic_names_and_types())):
        graph.warn_unsettled(args.spin_time)
    for name, types in sorted(graph.node.get_topic_names_and_types()):
        print(f'{name} [{", ".join(types)}]' if args.show_types else name)
    return 0


def _endpoints(graph: GraphClient, topic: str):
    """(publishers, subscriptions) of a topic, without this CLI's own endpoints."""
    publishers = graph.node.get_publishers_info_by_topic(topic)
    subscriptions = [
        s
        for s in graph.node.get_subscriptions_info_by_topic(topic)
        if not s.node_name.startswith('_ros2cli_')
    ]
    return publishers, subscriptions


def _endpoint_state(graph: GraphClient, topic: str):
    return [
        sorted((bytes(info.endpoint_gid), str(info.qos_profile)) for info in infos)
        for infos in _endpoints(graph, topic)
    ]


@_with_graph(quick_discovery=True)
def cmd_topic_info(graph, args) -> int:
    settled = graph.settle(
        args.spin_time,
        lambda: (graph.topic_types(args.topic), _endpoint_state(graph, args.topic)),
        ready=lambda: graph.topic_types(args.topic),
    )
    types = graph.topic_types(args.topic)
    if not types:
        raise CliError(
            f"Unknown topic '{args.topic}': no publisher or subscription of it after "
            f'{args.spin_time:g} s of discovery'
        )
    if not settled:
        graph.warn_unsettled(args.spin_time)
    type_name = types[0]
    publishers, subscriptions = _endpoints(graph, args.topic)
    print(f'Type: {type_name}')
    for label, infos in (('Publisher', publishers), ('Subscription', subscriptions)):
        print(f'{label} count: {len(infos)}')
        if args.verbose:
            for info in infos:
                print(f'  Node name: {info.node_name}')
                print(f'  Node namespace: {info.node_namespace}')
                print(f'  Endpoint type: {info.endpoint_type.name}')
                print(f'  Reliability: {info.qos_profile.reliability.name}')
                print(
                    f'  History (Depth): {info.qos_profile.history.name} '
                    f'({info.qos_profile.depth})'
                )
                print(f'  Durability: {info.qos_profile.durability.name}')
    return 0


@_with_graph()
def cmd_topic_echo(graph, args) -> int:
    from tactile_common.message_text import field_value, message_to_yaml, value_to_yaml

    type_name = graph.wait_for_topic_type(args.topic, args.timeout)
    msg_class = import_type(type_name)
    truncate = None if args.full_length else args.truncate_length
    received = [0]

    def on_message(msg):
        if args.field:
            try:
                text = value_to_yaml(field_value(msg, args.field), truncate, args.no_arr)
            except KeyError as error:
                raise CliError(f"Invalid field '{args.field}': {error.args[0]}") from None
        else:
            text = message_to_yaml(msg, truncate, args.no_arr)
        sys.stdout.write(text + '---\n')
        sys.stdout.flush()
        received[0] += 1

    graph.node.create_subscription(
        msg_class, args.topic, on_message, matching_qos(graph, args.topic)
    )
    while graph.context.ok():
        graph.executor.spin_once(timeout_sec=0.1)
        if args.once and received[0]:
            break
    return 0


@_with_graph()
def cmd_topic_hz(graph, args) -> int:
    type_name = graph.wait_for_topic_type(args.topic, args.timeout)
    arrivals: list[float] = []

    def on_message(_msg):
        arrivals.append(time.monotonic())
        del arrivals[: -(args.window + 1)]

    graph.node.create_subscription(
        import_type(type_name), args.topic, on_message, matching_qos(graph, args.topic)
    )
    next_report = time.monotonic() + 1.0
    while graph.context.ok():
        graph.executor.spin_once(timeout_sec=0.05)
        if time.monotonic() < next_report:
            continue
        next_report += 1.0
        if len(arrivals) < 2:
            print('no new messages', flush=True)
            continue
        gaps = [b - a for a, b in itertools.pairwise(arrivals)]
        mean = statistics.fmean(gaps)
        print(
            f'average rate: {1.0 / mean:.3f}\n\tmin: {min(gaps):.3f}s max: {max(gaps):.3f}s '
            f'std dev: {statistics.pstdev(gaps):.5f}s window: {len(gaps)}',
            flush=True,
        )
    return 0


@_with_graph(quick_discovery=True)
def cmd_node_list(graph, args) -> int:
    if not graph.settle(args.spin_time, graph.node_names):
        graph.warn_unsettled(args.spin_time)
    for name in graph.node_names():
        print(name)
    return 0


def _call_parameter_service(graph: GraphClient, args, srv_type, service: str, request):
    """Call ``service`` of the node ``args.node`` once discovery has seen the node offer it."""
    node = args.node if args.node.startswith('/') else '/' + args.node
    graph.wait_for_node_service(node, f'{node}/{service}', args.spin_time)
    return graph.call(srv_type, f'{node}/{service}', request)


@_with_graph(quick_discovery=True)
def cmd_param_list(graph, args) -> int:
    from rcl_interfaces.srv import ListParameters

    result = _call_parameter_service(
        graph, args, ListParameters, 'list_parameters', ListParameters.Request()
    )
    for name in sorted(result.result.names):
        print(f'  {name}')
    return 0


_TYPE_LABELS = {
    1: 'Boolean value is',
    2: 'Integer value is',
    3: 'Double value is',
    4: 'String value is',
    5: 'Byte values are',
    6: 'Boolean values are',
    7: 'Integer values are',
    8: 'Double values are',
    9: 'String values are',
}


@_with_graph(quick_discovery=True)
def cmd_param_get(graph, args) -> int:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    result = _call_parameter_service(
        graph, args, GetParameters, 'get_parameters', GetParameters.Request(names=[args.name])
    )
    if not result.values or result.values[0].type == 0:
        print(f'Parameter not set: {args.name}')
        return 1
    value = result.values[0]
    python_value = parameter_value_to_python(value)
    if isinstance(python_value, (list, tuple)) or hasattr(python_value, 'tolist'):
        python_value = list(python_value)
    print(f'{_TYPE_LABELS[value.type]}: {python_value}')
    return 0


_TYPE_NAMES = {
    0: 'not set',
    1: 'boolean',
    2: 'integer',
    3: 'double',
    4: 'string',
    5: 'byte array',
    6: 'boolean array',
    7: 'integer array',
    8: 'double array',
    9: 'string array',
}


def describe_lines(descriptor) -> list[str]:
    """ros2cli's text of one ParameterDescriptor: type, description, constraints."""
    lines = [f'Parameter name: {descriptor.name}', f'  Type: {_TYPE_NAMES[descriptor.type]}']
    if descriptor.description:
        lines.append(f'  Description: {descriptor.description}')
    constraints = []
    if descriptor.read_only:
        constraints.append('    Read only: true')
    for ranges in (descriptor.floating_point_range, descriptor.integer_range):
        if ranges:
            constraints.append(f'    Min value: {ranges[0].from_value}')
            constraints.append(f'    Max value: {ranges[0].to_value}')
            if ranges[0].step:
                constraints.append(f'    Step: {ranges[0].step}')
    if descriptor.additional_constraints:
        constraints.append(f'    Additional constraints: {descriptor.additional_constraints}')
    if constraints:
        lines += ['  Constraints:', *constraints]
    return lines


@_with_graph(quick_discovery=True)
def cmd_param_describe(graph, args) -> int:
    from rcl_interfaces.srv import DescribeParameters

    result = _call_parameter_service(
        graph,
        args,
        DescribeParameters,
        'describe_parameters',
        DescribeParameters.Request(names=args.names),
    )
    known = {d.name: d for d in result.descriptors if d.type != 0}
    missing = [name for name in args.names if name not in known]
    for name in args.names:
        if name in known:
            print('\n'.join(describe_lines(known[name])))
    for name in missing:
        print(f'Parameter not set: {name}')
    return 1 if missing else 0


@_with_graph(quick_discovery=True)
def cmd_param_set(graph, args) -> int:
    import yaml
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    try:
        value = yaml.safe_load(args.value)
    except yaml.YAMLError:
        value = args.value
    if value is None:
        value = args.value
    try:
        parameter = Parameter(args.name, value=value).to_parameter_msg()
    except (TypeError, ValueError) as error:
        raise CliError(f'Cannot set {args.name} to {args.value!r}: {error}') from None
    result = _call_parameter_service(
        graph, args, SetParameters, 'set_parameters', SetParameters.Request(parameters=[parameter])
    )
    outcome = result.results[0]
    if outcome.successful:
        print('Set parameter successful')
        return 0
    print(f'Setting parameter failed: {outcome.reason}')
    return 1


def cmd_interface_show(args) -> int:
    print(interface_text(args.type))
    return 0


# ----------------------------------------------------------------------------- parser


def _add_spin_time(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--spin-time',
        type=float,
        default=DISCOVERY_BOUND_S,
        help='the longest to wait for discovery to settle, in seconds (default: %(default)s); '
        'the verb answers as soon as it has',
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ros2',
        description=_usage_text(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    verbs = parser.add_subparsers(dest='verb', metavar='VERB')

    run = verbs.add_parser('run', help=VERBS['run'])
    run.add_argument('package')
    run.add_argument('executable')
    run.add_argument('argv', nargs=argparse.REMAINDER)
    run.set_defaults(handler=cmd_run)

    topic = verbs.add_parser('topic', help=VERBS['topic']).add_subparsers(
        dest='topic_verb', metavar='SUBVERB', required=True
    )
    listing = topic.add_parser('list', help='list the topics of the graph')
    listing.add_argument(
        '-t', '--show-types', action='store_true', help='also print each topic type'
    )
    _add_spin_time(listing)
    listing.set_defaults(handler=cmd_topic_list)

    echo = topic.add_parser('echo', help='print the messages of a topic')
    echo.add_argument('topic')
    echo.add_argument('--once', action='store_true', help='print the first message and exit')
    echo.add_argument(
        '--field', help='print only this (dotted) field, e.g. estimates or header.stamp'
    )
    echo.add_argument(
        '--no-arr', action='store_true', help='print sequence lengths instead of values'
    )
    echo.add_argument(
        '--truncate-length', type=int, default=128, help='longest array or string printed'
    )
    echo.add_argument('--full-length', '-f', action='store_true', help='never truncate')
    echo.add_argument(
        '--timeout', type=float, default=5.0, help='seconds to wait for the topic to appear'
    )
    echo.set_defaults(handler=cmd_topic_echo)

    hz = topic.add_parser('hz', help='print the publishing rate of a topic')
    hz.add_argument('topic')
    hz.add_argument('--window', '-w', type=int, default=10000, help='messages in the rate window')
    hz.add_argument(
        '--timeout', type=float, default=5.0, help='seconds to wait for the topic to appear'
    )
    hz.set_defaults(handler=cmd_topic_hz)

    info = topic.add_parser(
        'info', help='print type, publisher and subscription counts of a topic'
    )
    info.add_argument('topic')
    info.add_argument(
        '-v', '--verbose', action='store_true', help='also list endpoints with their QoS'
    )
    _add_spin_time(info)
    info.set_defaults(handler=cmd_topic_info)

    node = verbs.add_parser('node', help=VERBS['node']).add_subparsers(
        dest='node_verb', metavar='SUBVERB', required=True
    )
    node_list = node.add_parser('list', help='list the running nodes')
    _add_spin_time(node_list)
    node_list.set_defaults(handler=cmd_node_list)

    param = verbs.add_parser('param', help=VERBS['param']).add_subparsers(
        dest='param_verb', metavar='SUBVERB', required=True
    )
    param_list = param.add_parser('list', help='list the parameters of a node')
    param_list.add_argument('node')
    _add_spin_time(param_list)
    param_list.set_defaults(handler=cmd_param_list)
    param_get = param.add_parser('get', help='print a parameter value')
    param_get.add_argument('node')
    param_get.add_argument('name')
    _add_spin_time(param_get)
    param_get.set_defaults(handler=cmd_param_get)
    param_describe = param.add_parser(
        'describe', help='show parameters\' types, descriptions and constraints'
    )
    param_describe.add_argument('node')
    param_describe.add_argument('names', nargs='+', metavar='NAME')
    _add_spin_time(param_describe)
    param_describe.set_defaults(handler=cmd_param_describe)
    param_set = param.add_parser('set', help='set a parameter (value parsed as YAML)')
    param_set.add_argument('node')
    param_set.add_argument('name')
    param_set.add_argument('value')
    _add_spin_time(param_set)
    param_set.set_defaults(handler=cmd_param_set)

    interface = verbs.add_parser('interface', help=VERBS['interface']).add_subparsers(
        dest='interface_verb', metavar='SUBVERB', required=True
    )
    show = interface.add_parser(
        'show', help='print the definition of a message, service or action'
    )
    show.add_argument('type', help='e.g. tactile_msgs/msg/TactilePrediction')
    show.set_defaults(handler=cmd_interface_show)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ('-h', '--help'):
        build_parser().print_help()
        return 0
    if argv[0] not in VERBS:
        print(f"ros2: '{argv[0]}' is not a verb of this CLI.\n{_usage_text()}", file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (CliError, TypeNameError) as error:
        print(error, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:
        return 0


if __name__ == '__main__':
    sys.exit(main())
