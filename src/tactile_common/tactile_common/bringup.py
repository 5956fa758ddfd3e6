"""Graph checks for the launch-free bring-up scripts (tactile_ws/up.sh, status.sh).

``graph_probe wait --nodes a,b --topics /x,/y --timeout 30`` returns 0 once
every node and topic is in the ROS graph (one discovery session, not a new
process per poll). ``graph_probe rates --topics /x,/y --seconds 2`` prints
the measured rate of each topic.
"""

from __future__ import annotations

import argparse
import sys
import time

from tactile_common.cli import GraphClient, matching_qos
from tactile_common.interfaces import import_type


def _split(text: str) -> list[str]:
    return [item for item in (text or '').split(',') if item]


def wait_for_graph(
    graph: GraphClient, nodes: list[str], topics: list[str], timeout: float
) -> list[str]:
    """Names of the nodes/topics still missing after at most ``timeout`` seconds."""

    def missing():
        present_nodes = {name.rsplit('/', 1)[-1] for name in graph.node_names()}
        present_topics = {name for name, _types in graph.node.get_topic_names_and_types()}
        return [f'node {n}' for n in nodes if n not in present_nodes] + [
            f'topic {t}' for t in topics if t not in present_topics
        ]

    graph.spin_until(lambda: not missing(), timeout)
    return missing()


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
    rates = sub.add_parser('rates', help='print the rate of each topic')
    rates.add_argument('--topics', required=True)
    rates.add_argument('--seconds', type=float, default=2.0)
    args = parser.parse_args(argv)

    graph = GraphClient()
    try:
        if args.command == 'wait':
            missing = wait_for_graph(graph, _split(args.nodes), _split(args.topics), args.timeout)
            if missing:
                print(
                    f'still missing after {args.timeout:.0f} s: {", ".join(missing)}',
                    file=sys.stderr,
                )
                return 1
            return 0
        for topic, rate in measure_rates(graph, _split(args.topics), args.seconds).items():
            print(f'  {topic:28s} ' + ('not in graph' if rate is None else f'{rate:7.1f} Hz'))
        return 0
    finally:
        graph.close()


if __name__ == '__main__':
    sys.exit(main())
