"""``ros2 run tactile_tools collect``: collect a training set on the rig through the bridge.

    ros2 run tactile_tools collect --stimuli 1-9 --taps-per-stimulus 1000 --seed 1 \\
        --out train.h5

The paper's sampling (the same poses as ``generate_dataset`` with the same arguments): for each
stimulus, taps at random positions across the crest (+/- --position-range-mm) and orientations
(+/- --orientation-range-deg). Each tap is a Tap goal on /robot/tap (the bridge); its
TapObservation on /tactip/tap (matched by the result's tap_id) becomes one row of the data set
(tactile_common.dataset) with the commanded labels. Every pose is checked against the plate and
the workspace before anything is sent. Lost taps and controller drops are retried, then skipped;
the report (OUT.report.json) lists every skip with its reason. A fault is waited out: while the
bridge says it is not connected to the controller (/bridge/status), the tracker counts no camera
frames or falls silent (/tracker/status), or the Tap action server is gone, collecting pauses
(the bar says what it waits for) and goes on when it is back, retrying the tap the fault failed
without counting it; a pause longer than --fault-wait stops the run, resumable. Interrupted or
stopped runs are resumed by running the same command again. Exit code 0 when the set is
complete, 1 when the run stopped before the end (resumable), 2 on bad arguments, 130 when
interrupted (Ctrl-C or SIGTERM: the taps written so far are kept).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections import OrderedDict

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.action import ActionClient
from rclpy.node import Node
from tactile_common.conversions import stamp_to_ns
from tactile_common.dataset import DatasetError, partial_path
from tactile_common.node_support import INTERRUPTED_EXIT, cli_node, shutdown_as_interrupt
from tactile_common.plate import N_STIMULI, Plate, PlateError
from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS
from tactile_common.readiness import Readiness, bridge_problem, tracker_problem
from tactile_common.tap_sampling import (
    add_output_arguments,
    add_sampling_arguments,
    check_sampling_args,
    sampling_params,
)
from tactile_common.tap_targets import Pose2D
from tactip_driver.mcap_to_dataset import Observation
from tqdm import tqdm

from tactile_common import topics
from tactile_msgs.action import Tap
from tactile_msgs.msg import MarkerFrame, TapObservation

from .collect_core import (
    CollectedTap,
    CollectError,
    Collector,
    PoseCheck,
    RetryPolicy,
    TapFailed,
    plan_taps,
    report_path,
)

VERSION = '0.1.0'
#: Observations kept while waiting for their tap's result (a few taps' worth).
KEPT_OBSERVATIONS = 32


class RosTapper:
    """One tap: a Tap goal to the bridge, then the TapObservation with the result's tap_id."""

    def __init__(
        self,
        node: Node,
        action: str,
        depth_m: float,
        approach_m: float,
        server_timeout_s: float,
        result_timeout_s: float,
        observation_timeout_s: float,
        status_topics: dict | None = None,
        status_silence_s: float = 5.0,
    ):
        """``status_topics``: {'robot': the bridge's ~/status, 'camera': the tracker's}."""
        self.node = node
        self.depth_m, self.approach_m = depth_m, approach_m
        self.server_timeout_s = server_timeout_s
        self.result_timeout_s = result_timeout_s
        self.observation_timeout_s = observation_timeout_s
        self.action = action
        self.client = ActionClient(node, Tap, action)
        self.observations: OrderedDict = OrderedDict()
        self.observation_topic = topics.TAP_OBSERVATION
        node.create_subscription(
            TapObservation, self.observation_topic, self._on_observation, EVENT_QOS
        )
        self.readiness = Readiness()
        problems = {'robot': bridge_problem, 'camera': tracker_problem}
        for name, topic in (status_topics or {}).items():
            self.readiness.require(name, status_silence_s, topic)
            node.create_subscription(
                DiagnosticStatus,
                topic,
                lambda m, name=name: self.readiness.report(
                    name, problems[name]({kv.key: kv.value for kv in m.values}, m.message)
                ),
                STATUS_QOS,
            )
        self.readiness.require('tap_server', source=action)
        self._faults_seen = 0

    @shutdown_as_interrupt()
    def missing(self) -> str:
        """'' or what is missing now: the statuses heard so far and the Tap action server."""
        for _ in range(20):  # the statuses that came meanwhile, oldest first
            rclpy.spin_once(self.node, timeout_sec=0.0)
        ready = self.client.server_is_ready()
        self.readiness.report('tap_server', '' if ready else 'no Tap action server (bridge down?)')
        missing = self.readiness.summary()
        if not missing and self.readiness.faults != self._faults_seen:
            # Gone and back since the last look (within a retry's delay): still a fault.
            missing = 'a dependency that went missing and came back (see the statuses)'
        self._faults_seen = self.readiness.faults
        return missing

    @shutdown_as_interrupt()
    def idle(self, seconds: float) -> None:
        """Let ``seconds`` pass, hearing the statuses meanwhile."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            rclpy.spin_once(self.node, timeout_sec=left)

    def _on_observation(self, msg) -> None:
        self.observations[int(msg.tap_id)] = msg
        while len(self.observations) > KEPT_OBSERVATIONS:
            self.observations.popitem(last=False)

    @shutdown_as_interrupt()
    def wait_for_graph(self) -> str | None:
        """Why the graph is not ready (no Tap action server, no tracker, no reference yet),
        or None. The tracker publishes marker frames only once its reference is fixed; a tap
        before that is lost, and taps keep the sensor from giving it still, free frames."""
        if not self.client.wait_for_server(timeout_sec=self.server_timeout_s):
            return (
                f'no Tap action server on {self.action} within {self.server_timeout_s:g} s '
                '(is the bridge up?)'
            )
        deadline = time.monotonic() + self.server_timeout_s
        while not self.node.count_publishers(self.observation_topic):
            if time.monotonic() > deadline:
                return (
                    f'nothing publishes {self.observation_topic} within '
                    f'{self.server_timeout_s:g} s (is the tracker up?)'
                )
            rclpy.spin_once(self.node, timeout_sec=0.1)
        frames = []
        subscription = self.node.create_subscription(
            MarkerFrame, topics.DISPLACEMENT, frames.append, SENSOR_QOS
        )
        try:
            while not frames:
                if time.monotonic() > deadline:
                    return (
                        f'the tracker has no reference yet: no marker frame on '
                        f'{topics.DISPLACEMENT} within {self.server_timeout_s:g} s (is the '
                        'camera running, the sensor out of contact and still?)'
                    )
                rclpy.spin_once(self.node, timeout_sec=0.1)
        finally:
            self.node.destroy_subscription(subscription)
        return None

    def _spin_until(self, future, timeout_s: float):
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=timeout_s)
        return future.result() if future.done() else None

    @shutdown_as_interrupt()
    def tap(self, target: Pose2D) -> CollectedTap:
        if not self.client.wait_for_server(timeout_sec=self.server_timeout_s):
            raise TapFailed('unavailable', 'no Tap action server (bridge down?)')
        goal = Tap.Goal(
            x=target.x,
            y=target.y,
            theta=target.theta,
            depth=self.depth_m,
            approach_height=self.approach_m,
        )
        handle = self._spin_until(self.client.send_goal_async(goal), self.server_timeout_s)
        if handle is None:
            raise TapFailed('unavailable', 'the bridge did not answer the Tap goal')
        if not handle.accepted:
            raise TapFailed('rejected', 'goal rejected (bridge busy or not ready)')
        answer = self._spin_until(handle.get_result_async(), self.result_timeout_s)
        if answer is None:
            handle.cancel_goal_async()
            raise TapFailed('no result', f'no Tap result within {self.result_timeout_s:g} s')
        result = answer.result
        if not result.success:
            raise TapFailed.from_result(result.message)
        deadline = time.monotonic() + self.observation_timeout_s
        while result.tap_id not in self.observations:
            if time.monotonic() > deadline:
                raise TapFailed(
                    'lost',
                    f'lost tap: no TapObservation for tap_id {result.tap_id} within '
                    f'{self.observation_timeout_s:g} s of its result',
                )
            rclpy.spin_once(self.node, timeout_sec=0.05)
        msg = self.observations.pop(result.tap_id)
        observation = Observation(
            int(msg.tap_id),
            stamp_to_ns(msg.header.stamp),
            np.asarray(msg.displacement, dtype=np.float32),
            (target.x, target.y, target.theta),
            int(msg.n_filled),
        )
        return CollectedTap(
            observation, int(msg.n_markers), int(msg.n_tracked), int(msg.frames_averaged)
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='collect', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_sampling_arguments(parser, taps_default=100)
    parser.add_argument('--out', required=True, help='output data set, e.g. train.h5')
    parser.add_argument(
        '--approach-mm', type=float, default=1.0, help='start of the press above the crest (mm)'
    )
    parser.add_argument(
        '--y-mm', type=float, default=0.0, help='position along the ridges (work y, mm)'
    )
    parser.add_argument(
        '--workspace-mm',
        type=float,
        nargs=4,
        default=[-330.0, 330.0, -100.0, 100.0],
        metavar=('X_LO', 'X_HI', 'Y_LO', 'Y_HI'),
        help='tap targets must lie in this work-frame box (mm; default the decision node\'s)',
    )
    parser.add_argument(
        '--yaw-limits-deg',
        type=float,
        nargs=2,
        default=[-90.0, 90.0],
        metavar=('LO', 'HI'),
        help='tap yaw limits (deg; default -90 90)',
    )
    parser.add_argument(
        '--scene',
        default=None,
        help='scene YAML of the stimulus plate (default: the one installed with tactile_common)',
    )
    parser.add_argument('--action', default=topics.ROBOT_TAP_ACTION, help='Tap action name')
    parser.add_argument(
        '--retries', type=int, default=3, help='retries of a lost or failed tap (default 3)'
    )
    parser.add_argument(
        '--backoff-s',
        type=float,
        default=1.0,
        help='seconds before the first retry, doubling with each (default 1)',
    )
    parser.add_argument(
        '--max-consecutive-skips',
        type=int,
        default=5,
        help='stop (resumable) after this many skipped taps in a row (default 5)',
    )
    parser.add_argument(
        '--server-timeout',
        type=float,
        default=30.0,
        help='seconds to wait for the bridge and the tracker (default 30)',
    )
    parser.add_argument(
        '--tap-timeout', type=float, default=60.0, help='seconds for a Tap result (default 60)'
    )
    parser.add_argument(
        '--observation-timeout',
        type=float,
        default=5.0,
        help='seconds after the result for its TapObservation, else the tap is lost (default 5)',
    )
    parser.add_argument(
        '--fault-wait',
        type=float,
        default=600.0,
        help='longest pause for a missing robot, camera or bridge before the run stops, '
        'resumable (s, default 600)',
    )
    parser.add_argument(
        '--status-silence',
        type=float,
        default=5.0,
        help='a node whose ~/status has been silent this long is missing (s, default 5)',
    )
    parser.add_argument(
        '--bridge-status', default='/bridge/status', help="the bridge's ~/status topic"
    )
    parser.add_argument(
        '--tracker-status', default='/tracker/status', help="the tracker's ~/status topic"
    )
    parser.add_argument(
        '--contact-threshold-px',
        type=float,
        default=1.0,
        help='contact where the largest marker displacement exceeds this (px, as mcap_to_dataset)',
    )
    add_output_arguments(parser)
    return parser


def check_args(args) -> None:
    """Value checks argparse cannot do; ValueError with the reason."""
    check_sampling_args(args)
    if args.approach_mm < 0 or not math.isfinite(args.approach_mm):
        raise ValueError(f'--approach-mm must be >= 0, got {args.approach_mm}')
    for name in ('server_timeout', 'tap_timeout', 'observation_timeout', 'status_silence'):
        if not getattr(args, name) > 0:
            raise ValueError(f'--{name.replace("_", "-")} must be > 0')
    if os.path.exists(args.out) and not args.overwrite:
        raise ValueError(f'{args.out} already exists (pass --overwrite to replace it)')


def dataset_attrs(args, plate: Plate) -> dict:
    """The data set's attributes: what a resumed run must agree with."""
    params = {
        'collector': f'tactile_tools.collect {VERSION}',
        **sampling_params(args),
        'approach_mm': args.approach_mm,
        'y_mm': args.y_mm,
        'contact_threshold_px': args.contact_threshold_px,
        'position_frame': 'work frame x of the apex minus the crest x (mm), as commanded',
        'orientation': 'sensor yaw about work z (deg), as commanded',
        'scene': dataclasses.asdict(plate),
        'lroc': {k: plate.lroc(k) for k in range(1, N_STIMULI + 1)},
    }
    return {'source': 'recording', 'seed': args.seed, 'params_json': json.dumps(params)}


def prepare(args):
    """(plan, check, attrs, policy) of parsed ``args``; ValueError or CollectError when bad."""
    check_args(args)
    plate = Plate.load(args.scene)
    plan = plan_taps(
        args.stimuli,
        args.taps_per_stimulus,
        args.seed,
        args.position_range_mm,
        args.orientation_range_deg,
        args.batch,
    )
    check = PoseCheck.from_ranges(
        plate,
        [v * 1e-3 for v in args.workspace_mm],
        [math.radians(v) for v in args.yaw_limits_deg],
        args.y_mm * 1e-3,
    )
    check.check_plan(plan)
    policy = RetryPolicy(args.retries, args.backoff_s, args.max_consecutive_skips, args.fault_wait)
    return plan, check, dataset_attrs(args, plate), policy


def main(argv=None) -> int:
    args, ros_args = build_parser().parse_known_args(argv)
    try:
        plan, check, attrs, policy = prepare(args)
    except (ValueError, PlateError, CollectError) as error:
        print(f'collect: error: {error}', file=sys.stderr)
        return 2
    try:
        with cli_node('collect', ros_args) as node:
            return collect(args, node, plan, check, attrs, policy)
    except (DatasetError, CollectError) as error:
        print(f'collect: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f'collect: interrupted; {partial_path(args.out)} keeps the taps written so far: '
            'run the same command again to resume',
            file=sys.stderr,
        )
        return INTERRUPTED_EXIT


def collect(args, node: Node, plan, check, attrs, policy) -> int:
    """Wait for the graph, then collect; the exit code."""
    tapper = RosTapper(
        node,
        args.action,
        args.depth_mm * 1e-3,
        args.approach_mm * 1e-3,
        args.server_timeout,
        args.tap_timeout,
        args.observation_timeout,
        {'robot': args.bridge_status, 'camera': args.tracker_status},
        args.status_silence,
    )
    not_ready = tapper.wait_for_graph()
    if not_ready:
        print(f'collect: {not_ready}', file=sys.stderr)
        return 1
    collector = Collector(
        args.out,
        plan,
        check,
        tapper,
        attrs,
        policy,
        args.contact_threshold_px,
        restart=args.restart,
        sleep=tapper.idle,
        missing=tapper.missing,
    )
    with tqdm(
        total=len(plan),
        initial=collector.next_index,
        unit='tap',
        disable=args.quiet,
        desc=os.path.basename(args.out),
    ) as bar:
        report = collector.run(bar)
    print(report.summary())
    print(f'collect: report in {report_path(args.out)}')
    return 0 if report.complete else 1


if __name__ == '__main__':
    sys.exit(main())
