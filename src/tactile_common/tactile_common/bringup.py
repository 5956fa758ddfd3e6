"""Graph checks for the launch-free bring-up scripts (tactile_ws/up.sh, status.sh).

``graph_probe wait --nodes a,b --topics /x,/y --timeout 30`` returns 0 once
every node and topic is in the ROS graph (one discovery session, not a new
process per poll); with ``--watch a=PID,b=PID`` it gives up as soon as one
of those processes has exited, naming it. ``graph_probe rates --topics /x,/y
--seconds 2`` prints the measured rate of each topic. ``graph_probe statuses
--nodes a,b`` prints each node's latest ``~/status`` (level and message).
"""

from __future__ import annotations

import argparse
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus

from tactile_common.cli import GraphClient, matching_qos
from tactile_common.interfaces import import_type
from tactile_common.node_support import LEVELS
from tactile_common.qos import STATUS_QOS


def _split(text: str) -> list[str]:
    return [item for item in (text or '').split(',') if item]


def process_exited(pid: int) -> bool:
    """Has process ``pid`` ended? A zombie (exited, not yet reaped by its parent) has."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            state = stat.read().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state in ('Z', 'X')


def _watched(text: str) -> dict[str, int]:
    pairs = (item.partition('=') for item in _split(text))
    return {name: int(pid) for name, _sep, pid in pairs}


def wait_for_graph(
    graph: GraphClient,
    nodes: list[str],
    topics: list[str],
    timeout: float,
    watch: dict[str, int] | None = None,
) -> tuple[list[str], list[str]]:
    """(missing, exited): the nodes/topics still missing after at most ``timeout`` seconds,
    and the names of the ``watch`` processes (name -> pid) that ended meanwhile; the wait
    stops as soon as one has (a bring-up with a dead node cannot complete)."""

    def missing():
        present_nodes = {name.rsplit('/', 1)[-1] for name in graph.node_names()}
        present_topics = {name for name, _types in graph.node.get_topic_names_and_types()}
        return [f'node {n}' for n in nodes if n not in present_nodes] + [
            f'topic {t}' for t in topics if t not in present_topics
        ]

    def exited():
        return [name for name, pid in (watch or {}).items() if process_exited(pid)]

    graph.spin_until(lambda: exited() or not missing(), timeout)
    return missing(), exited()


def latest_statuses(
    graph: GraphClient, nodes: list[str], timeout: float
) -> dict[str, object | None]:
    """Each node's latest ``~/status`` (DiagnosticStatus) within ``timeout`` s (None: none)."""
    latest: dict[str, object | None] = dict.fromkeys(nodes)
    for name in nodes:

        def keep(msg, name=name):
            latest[name] = msg

        graph.node.create_subscription(DiagnosticStatus, f'/{name}/status', keep, STATUS_QOS)
    graph.spin_until(lambda: all(latest.values()), timeout)
    return latest


def measure_rates(
    graph: GraphClient, topics: list[str], seconds: float, discovery_timeout: float = 3.0
) -> dict[str, float | None]:
    """Messages per second on each topic over ``seconds`` (None: topic not in the graph)."""
    graph.spin_until(lambda: all(graph.topic_types(t) for t in topics), discovery_timeout)
    counts: dict[str, int] = {}
    for topic in topics:
        types = graph.topic_types(topic)
        if not types:
            continue
        counts[topic] = 0

        def count(_msg, topic=topic):
            counts[topic] += 1

        graph.node.create_subscription(
            import_type(types[0]), topic, count, matching_qos(graph, topic)
        )
    # Matching a new subscription takes a moment; start counting once each
    # topic delivered (or the wait is over, for topics nobody publishes on).
    graph.spin_until(lambda: all(counts.values()), discovery_timeout)
    for topic in counts:
        counts[topic] = 0
    start = time.monotonic()
    graph.spin_for(seconds)
    elapsed = time.monotonic() - start
    return {topic: (counts[topic] / elapsed if topic in counts else None) for topic in topics}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='graph_probe',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest='command', required=True)
    wait = sub.add_parser('wait', help='wait until nodes and topics exist')
    wait.add_argument('--nodes', default='')
    wait.add_argument('--topics', default='')
    wait.add_argument('--timeout', type=float, default=30.0)
    wait.add_argument(
        '--watch', default='', help='NAME=PID,...: stop waiting once one of them has exited'
    )
    rates = sub.add_parser('rates', help='print the rate of each topic')
    rates.add_argument('--topics', required=True)
    rates.add_argument('--seconds', type=float, default=2.0)
    statuses = sub.add_parser('statuses', help="print each node's latest ~/status")
    statuses.add_argument('--nodes', required=True)
    statuses.add_argument('--timeout', type=float, default=3.0)
    args = parser.parse_args(argv)

    graph = GraphClient()
    try:
        if args.command == 'wait':
            missing, exited = wait_for_graph(
                graph, _split(args.nodes), _split(args.topics), args.timeout, _watched(args.watch)
            )
            if exited:
                print(f'exited during the bring-up: {", ".join(exited)}', file=sys.stderr)
            elif missing:
                print(
                    f'still missing after {args.timeout:.0f} s: {", ".join(missing)}',
                    file=sys.stderr,
                )
            return 1 if exited or missing else 0
        if args.command == 'statuses':
            level_names = {value: name.upper() for name, value in LEVELS.items()}
            for name, msg in latest_statuses(graph, _split(args.nodes), args.timeout).items():
                text = (
                    f'no ~/status within {args.timeout:g} s'
                    if msg is None
                    else f'{level_names.get(msg.level, msg.level)} {msg.message}'
                )
                print(f'  {name:16s} {text}')
            return 0
        for topic, rate in measure_rates(graph, _split(args.topics), args.seconds).items():
            print(f'  {topic:28s} ' + ('not in graph' if rate is None else f'{rate:7.1f} Hz'))
        return 0
    finally:
        graph.close()


if __name__ == '__main__':
    sys.exit(main())
