"""``ros2 run sequential_decision episodes``: run episodes on the live graph and report them.

    ros2 run sequential_decision episodes --count 10 [--timeout 300] [--json]

Calls the decision node's ``/decision/start``, then prints as they happen each
tap's prediction (mode +/- std and entropy per quantity, paper units) and
each decision (localised, flat: nothing to localise, or given up, with the
reason and the error against the episode's ground truth: its start pose
through the plate's pose -> label mapping), and at the end a summary: errors,
taps per decision, rejection and give-up rates, the flat calls (right and
wrong), wrong accepted decisions, the correct-answer rate, and latencies
(TapObservation -> TactilePrediction and AT_DEPTH -> prediction measured here;
prediction -> next Tap goal or Decision from the decision node's status).
The last line is one JSON object of the figures.

While the decision node waits out a fault (robot, camera or predictor missing) this says what
it waits for. If the decision node itself dies mid-run (its ~/status silent for
--status-silence seconds, or gone from the graph), this says so, names the undecided
episodes and stops with the figures so far.
Exit code 0 when every episode ended in a decision (an answer or a stated
give-up), 1 otherwise (a timeout, the decision node died or refused), 2 on bad arguments, 130
when interrupted (Ctrl-C or SIGTERM; the decision node goes on with the episodes queued).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from tactile_common.decision_outcome import outcome_name
from tactile_common.node_support import INTERRUPTED_EXIT, cli_node
from tactile_common.plate import Plate
from tactile_common.qos import EVENT_QOS, STATUS_QOS
from tactile_common.readiness import Readiness

from tactile_common import topics
from tactile_msgs.msg import Decision, TactilePrediction, TapEvent, TapObservation
from tactile_msgs.srv import StartEpisodes

from .episode_metrics import EpisodeResult, label_truth, summarise, summary_lines
from .fusion import UNITS
from .prediction_check import TO_PAPER_UNITS, PredictionRefused, prediction_mixtures

#: How the report shows each outcome.
VERDICTS = {'localised': 'LOCALISED', 'flat': 'FLAT (nothing to localise)', 'gave_up': 'GAVE UP'}


def percentiles(samples_s) -> dict:
    if not samples_s:
        return {'n': 0, 'median_ms': None, 'p99_ms': None}
    data = np.asarray(samples_s) * 1e3
    return {
        'n': len(data),
        'median_ms': round(float(np.median(data)), 2),
        'p99_ms': round(float(np.percentile(data, 99)), 2),
    }


class EpisodeWatcher(Node):
    """Listens to the loop's topics and keeps what the report needs."""

    def __init__(
        self,
        decision_node: str = '/decision',
        echo=print,
        status_topics=(),
        status_silence_s: float = 10.0,
    ):
        super().__init__('episodes_cli')
        self.echo = echo
        self.decision_node = decision_node.rstrip('/')
        #: The decision node itself: missing once its ~/status falls silent.
        self.readiness = Readiness()
        self.readiness.require('decision node', status_silence_s, f'{self.decision_node}/status')
        self.waiting_for = ''
        self.observed_at: dict = {}
        self.at_depth_at: dict = {}
        self.observation_to_prediction: list = []
        self.at_depth_to_prediction: list = []
        self.decisions: list = []
        self.status: dict = {}
        self.create_subscription(TapObservation, topics.TAP_OBSERVATION, self._on_tap, EVENT_QOS)
        self.create_subscription(TapEvent, topics.ROBOT_TAP_EVENT, self._on_event, EVENT_QOS)
        self.create_subscription(
            TactilePrediction, topics.PREDICTION, self._on_prediction, EVENT_QOS
        )
        self.create_subscription(Decision, topics.DECISION, self._on_decision, EVENT_QOS)
        self.create_subscription(
            DiagnosticStatus, f'{self.decision_node}/status', self._on_status, STATUS_QOS
        )
        self.start_client = self.create_client(StartEpisodes, f'{self.decision_node}/start')
        #: The latest key/values of other nodes' status topics (soak, tests).
        self.statuses: dict = {}
        for topic in status_topics:
            self.create_subscription(
                DiagnosticStatus,
                topic,
                lambda message, topic=topic: self.statuses.__setitem__(
                    topic, {kv.key: kv.value for kv in message.values}
                ),
                STATUS_QOS,
            )

    def _on_tap(self, message: TapObservation) -> None:
        self.observed_at[message.tap_id] = time.monotonic()

    def _on_event(self, message: TapEvent) -> None:
        if message.phase == TapEvent.AT_DEPTH:
            self.at_depth_at[message.tap_id] = time.monotonic()

    def _on_prediction(self, message: TactilePrediction) -> None:
        now = time.monotonic()
        if message.tap_id in self.observed_at:
            self.observation_to_prediction.append(now - self.observed_at.pop(message.tap_id))
        if message.tap_id in self.at_depth_at:
            self.at_depth_to_prediction.append(now - self.at_depth_at.pop(message.tap_id))
        try:
            mixtures = prediction_mixtures(message.estimates)
        except PredictionRefused as refused:
            self.echo(f'  tap {message.tap_id}: refused prediction ({refused.reason}: {refused})')
            return
        parts = [
            f'{name} {m.mode()[0]:+7.2f} +/- {m.std()[0]:5.2f} {UNITS[name]} '
            f'(H {m.entropy()[0]:+.2f})'
            for name, m in mixtures.items()
        ]
        self.echo(f'  tap {message.tap_id:4d}: ' + ', '.join(parts))

    def _on_decision(self, message: Decision) -> None:
        self.decisions.append(message)

    def _on_status(self, message: DiagnosticStatus) -> None:
        self.status = {kv.key: kv.value for kv in message.values}
        self.readiness.report('decision node')
        # What is missing, without how long (that changes every status).
        waiting = re.sub(r' \(for \d+ s\)', '', self.status.get('waiting_for', ''))
        if waiting != self.waiting_for:
            self.echo(f'  waiting for: {waiting}' if waiting else '  nothing missing: going on')
            self.waiting_for = waiting

    def died(self) -> str:
        """'' while the decision node is alive, else how it is known to have died."""
        missing = self.readiness.summary()
        if missing:
            return missing
        topic = f'{self.decision_node}/status'
        if self.status and not self.count_publishers(topic):
            return f'decision node: nothing publishes {topic} any more (the process ended)'
        return ''


def decision_result(message: Decision, truth) -> EpisodeResult:
    """A Decision (SI) against the truth labels, in the paper's units."""
    estimate = {e.name: e.mode * TO_PAPER_UNITS.get(e.name, 1.0) for e in message.estimates}
    return EpisodeResult(
        accepted=message.accepted,
        n_taps=len(message.tap_ids),
        truth=label_truth(truth),
        estimate=estimate,
        reason=message.reason,
        outcome=outcome_name(message),
    )


def result_lines(result: EpisodeResult) -> list[str]:
    """How one episode ended, whether that was right (simulation's truth) and its errors."""
    lines = [f'  => {VERDICTS[result.ended]} after {result.n_taps} tap(s): {result.reason}']
    if result.ended == 'flat':
        lines.append('     right: the flat stimulus' if result.on_flat else '     WRONG: a ridge')
    elif result.ended == 'localised' and result.on_flat:
        lines.append('     WRONG: the flat stimulus, nothing to localise')
    errors = ', '.join(
        f'{q} error {e:+.2f} {UNITS[q]}'
        for q in ('position', 'orientation', 'curvature')
        if (e := result.error(q)) is not None
    )
    if errors:
        lines.append(f'     {errors}')
    return lines


def run_episodes(
    watcher: EpisodeWatcher, count: int, timeout_s: float, plate: Plate, echo=print
) -> dict:
    """Start ``count`` episodes, follow them until all decided or the timeout; the figures."""
    if not watcher.start_client.wait_for_service(timeout_sec=min(timeout_s, 30.0)):
        raise RuntimeError(f'no {watcher.decision_node}/start service (is the decision node up?)')
    future = watcher.start_client.call_async(StartEpisodes.Request(episodes=count))
    rclpy.spin_until_future_complete(watcher, future, timeout_sec=10.0)
    response = future.result()
    if response is None or not response.accepted:
        raise RuntimeError(
            'the decision node did not start episodes: '
            + (response.message if response else 'no reply within 10 s')
        )
    truths = [
        plate.label(x, theta)
        for x, theta in zip(response.start_x, response.start_theta, strict=True)
    ]
    first = response.first_episode
    seen = len(watcher.decisions)
    results = []
    died = stopped = ''
    started = time.monotonic()
    for k, truth in enumerate(truths):
        echo(
            f'episode {first + k}: start over stimulus {truth.stimulus} at '
            f'{truth.position_mm:+.2f} mm, {truth.orientation_deg:+.1f} deg (ground truth)'
        )
        while len(watcher.decisions) <= seen + k:
            if time.monotonic() - started > timeout_s:
                break
            rclpy.spin_once(watcher, timeout_sec=0.05)
            died = watcher.died()
            if died:
                break
        if len(watcher.decisions) <= seen + k:
            if died:
                stopped = (
                    f'the decision node {watcher.decision_node} died mid-run ({died}): '
                    f'episodes {first + k} to {first + count - 1} were not decided'
                )
            else:
                stopped = f'no decision within the {timeout_s:g} s timeout'
            echo(f'episode {first + k}: {stopped}')
            break
        result = decision_result(watcher.decisions[seen + k], truth)
        results.append(result)
        for line in result_lines(result):
            echo(line)
    # One more status message carries the last reaction times.
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        rclpy.spin_once(watcher, timeout_sec=0.05)
    summary = summarise(results)
    summary['episodes_requested'] = count
    summary['stopped'] = stopped
    summary['wall_s'] = round(time.monotonic() - started, 1)
    summary['latency'] = {
        'observation_to_prediction': percentiles(watcher.observation_to_prediction),
        'at_depth_to_prediction': percentiles(watcher.at_depth_to_prediction),
        'prediction_to_goal_or_decision': {
            'n': int(watcher.status.get('latency_ms.reaction.n', 0) or 0),
            'median_ms': _float(watcher.status.get('latency_ms.reaction.p50')),
            'p99_ms': _float(watcher.status.get('latency_ms.reaction.p99')),
        },
    }
    summary['failures'] = int(watcher.status.get('count.failures', 0) or 0)
    summary['results'] = [
        {
            'episode': first + k,
            'accepted': r.accepted,
            'outcome': r.ended,
            'taps': r.n_taps,
            'errors': {q: r.error(q) for q in r.estimate if r.error(q) is not None},
            'reason': r.reason,
        }
        for k, r in enumerate(results)
    ]
    return summary


def _float(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def latency_lines(latency: dict) -> list[str]:
    names = {
        'observation_to_prediction': 'TapObservation -> TactilePrediction',
        'at_depth_to_prediction': 'AT_DEPTH -> TactilePrediction',
        'prediction_to_goal_or_decision': 'prediction -> next Tap goal or Decision',
    }
    lines = []
    for key, label in names.items():
        figures = latency[key]
        if not figures.get('n'):
            lines.append(f'{label}: no samples')
            continue
        lines.append(
            f"{label} (wall clock): median {figures['median_ms']:.2f} ms, "
            f"p99 {figures['p99_ms']:.2f} ms "
            f"({figures['n']} samples)"
        )
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='episodes', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument('--count', type=int, default=5, help='episodes to run (default 5)')
    parser.add_argument(
        '--timeout', type=float, default=600.0, help='seconds for all of them (default 600)'
    )
    parser.add_argument(
        '--node', default='/decision', help='the decision node (default /decision)'
    )
    parser.add_argument('--scene', default=None, help='plate file (default: the installed one)')
    parser.add_argument(
        '--status-silence',
        type=float,
        default=10.0,
        help="the decision node has died when its ~/status is silent this long (s, default 10)",
    )
    args, ros_args = parser.parse_known_args(argv)
    if (
        args.count < 1
        or not math.isfinite(args.timeout)
        or args.timeout <= 0
        or not args.status_silence > 0
    ):
        print(
            'episodes: --count must be >= 1, --timeout and --status-silence positive',
            file=sys.stderr,
        )
        return 2
    plate = Plate.load(args.scene)
    try:
        with cli_node(
            lambda: EpisodeWatcher(args.node, status_silence_s=args.status_silence), ros_args
        ) as watcher:
            summary = run_episodes(watcher, args.count, args.timeout, plate)
    except RuntimeError as error:
        print(f'episodes: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            'episodes: interrupted; the decision node goes on with the episodes it has queued',
            file=sys.stderr,
        )
        return INTERRUPTED_EXIT
    print('\n== summary')
    for line in summary_lines(summary) + latency_lines(summary['latency']):
        print(line)
    if summary['stopped']:
        print(f'stopped early: {summary["stopped"]}')
    print(json.dumps(summary))
    return 0 if summary['episodes'] == args.count else 1


if __name__ == '__main__':
    raise SystemExit(main())
