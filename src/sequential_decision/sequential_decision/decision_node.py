"""ROS 2 node: the sequential decision, taps -> predictions -> accept or re-tap.

    ros2 run sequential_decision decision_node --ros-args -r __node:=decision

Service ``~/start`` (tactile_msgs/StartEpisodes): run N episodes one after
another. Each episode sends ``Tap`` goals to the bridge (``/robot/tap``),
takes the predictor's ``/tactip/prediction`` for each tap (matched by the
tap id of the bridge's AT_DEPTH event on ``/robot/tap_event``), asks the
policy, and ends in one ``tactile_msgs/Decision`` on ``/tactip/decision``
(localised; flat, nothing to localise; or given up with the reason).
Per-tap progress and counters go to ``~/status``. The logic is in the ROS-free ``decision_core``,
``policies`` and ``prediction_check``; this node maps messages and parameters
to them. Policy parameters take effect at the next decision when set with
``ros2 param set``.

No message stops the node: a prediction that is not whole, or is for a tap id
the node never heard of, is refused and counted by reason
(``rejected.prediction.<reason>``); a refused prediction for the tap an
episode awaits fails that tap (retried or given up with the reason). Any
exception in a callback is counted (``rejected.internal_error``, logged once
per kind) and ends the running episode with a stated give-up. ``~/start`` is
refused while the predictor's last ``~/status`` (``predictor_status_topic``)
says ``models_loaded: false``; with no predictor status heard it is not.

A fault is waited out, not burnt through (``tactile_common.readiness``): while the robot (the
bridge's ``~/status`` says not connected, or the Tap action server is gone), the camera (the
tracker's ``~/status`` counts no frames) or the predictor (no model) is unavailable, or one of
those nodes has been silent for ``status_silence_s``, no episode starts and a failed tap's retry
waits (its failed attempt not counted). After ``fault_wait_s`` of waiting, the episode in
flight and every queued one are given up with what was missing. ``~/status`` says what it is
waiting for (``waiting_for``).
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from mdn_perception.data import QUANTITIES as SPECS
from rclpy.action import ActionClient
from rclpy.node import Node
from tactile_common.callback_guard import CallbackGuard
from tactile_common.conversions import yaw_of
from tactile_common.decision_outcome import OUTCOME_CODES, outcome_name
from tactile_common.health import HealthCounters
from tactile_common.node_support import declare, pending_value, spin_node, status_message
from tactile_common.plate import N_STIMULI, Plate, PlateError
from tactile_common.qos import EVENT_QOS, STATUS_QOS
from tactile_common.readiness import (
    FaultWait,
    Readiness,
    bridge_problem,
    predictor_problem,
    tracker_problem,
)
from tactile_common.sim_time import rig_now
from tactile_common.tap_targets import Pose2D, TargetLimits

from tactile_common import topics
from tactile_msgs.action import Tap
from tactile_msgs.msg import (
    Decision,
    GaussianMixture,
    QuantityEstimate,
    TactilePrediction,
    TapEvent,
)
from tactile_msgs.srv import StartEpisodes

from .ambiguity import AmbiguityMap, AmbiguityMapError
from .decision_core import EpisodeRunner, SendTap, Timeouts
from .fusion import QUANTITIES
from .policies import HUBER_GAP, POLICIES, PolicySettings, default_thresholds
from .prediction_check import TO_PAPER_UNITS, PredictionRefused, prediction_mixtures

POLICY_PARAMS = (
    'policy',
    'quantities',
    'max_taps',
    'retap_region_mm',
    'retap_region_deg',
    'trusted_range_mm',
    'active_region_mm',
    'flat_outcome',
    'flat_threshold',
    'trust_risk',
    *(f'threshold.{q}' for q in QUANTITIES),
    *(f'fused_threshold.{q}' for q in QUANTITIES),
)
TIMEOUT_PARAMS = ('tap_timeout_s', 'prediction_timeout_s', 'retry_delay_s', 'max_tap_retries')
LATENCY_WINDOW = 2000
#: Callbacks an episode's progress runs in: an exception there ends the running episode.
EPISODE_CALLBACKS = ('prediction', 'tap event', 'tick', 'tap goal', 'tap result')


#: What a flat call ("nothing to localise") never claims.
UNCLAIMED_WHEN_FLAT = ('position', 'orientation')
#: Predictions held while the awaited tap's id is not known yet (AT_DEPTH still on its way).
MAX_HELD = 50
#: Tap ids remembered from AT_DEPTH events and tap results (a prediction for any other is
#: for an unknown tap).
MAX_KNOWN_TAPS = 1000


def estimate_message(estimate) -> QuantityEstimate:
    """A fusion.Estimate (paper units) as a QuantityEstimate (SI), every mixture component."""
    scale = 1.0 / TO_PAPER_UNITS[estimate.name]
    mixture = estimate.mixture
    # Entropy of the density in SI units: H_SI = H + log(scale).
    return QuantityEstimate(
        name=estimate.name,
        unit=SPECS[estimate.name].si_unit,
        mode=estimate.mode * scale,
        mean=estimate.mean * scale,
        std=estimate.std * scale,
        entropy=estimate.entropy + math.log(scale),
        mixture=GaussianMixture(
            weights=[float(v) for v in mixture.weights[0]],
            means=[float(v) * scale for v in mixture.means[0]],
            sigmas=[float(v) * scale for v in mixture.sigmas[0]],
        ),
    )


def finite_estimate(message: QuantityEstimate) -> bool:
    m = message.mixture
    values = (message.mode, message.mean, message.std, message.entropy)
    return all(math.isfinite(v) for v in (*values, *m.weights, *m.means, *m.sigmas))


def decision_message(outcome) -> tuple[Decision, list]:
    """The Decision of an EpisodeOutcome (no stamp) and the names of the estimates left out
    because a value was not finite. A flat call carries no position or orientation."""
    name = outcome.outcome
    estimates, dropped = [], []
    for estimate in outcome.estimates.values():
        if name == 'flat' and estimate.name in UNCLAIMED_WHEN_FLAT:
            continue
        message = estimate_message(estimate)
        (estimates if finite_estimate(message) else dropped).append(message)
    reason = f'episode {outcome.episode} ({outcome.policy}): {outcome.reason}'
    if dropped:
        reason += f' [left out: {", ".join(m.name for m in dropped)}, not finite]'
    decision = Decision(
        tap_ids=[int(t) for t in outcome.tap_ids],
        estimates=estimates,
        accepted=name != 'gave_up',
        outcome=OUTCOME_CODES[name],
        reason=reason,
    )
    decision.header.frame_id = 'episode'
    return decision, [m.name for m in dropped]


def percentiles_ms(values) -> dict:
    if not values:
        return {'n': 0}
    data = np.asarray(values) * 1e3
    return {
        'n': len(data),
        'p50': round(float(np.percentile(data, 50)), 2),
        'p99': round(float(np.percentile(data, 99)), 2),
    }


class DecisionNode(Node):
    """Thin ROS wrapper around EpisodeRunner and the policies."""

    def __init__(self, **kwargs):
        super().__init__('decision', **kwargs)
        self._live_ready = False
        d = PolicySettings()
        self._declare_policy_params(d)
        timeouts = Timeouts()
        self._timeout_values = {
            'tap_timeout_s': self._live(
                'tap_timeout_s',
                timeouts.tap_timeout_s,
                'seconds from a Tap goal to its result',
            ),
            'prediction_timeout_s': self._live(
                'prediction_timeout_s',
                timeouts.prediction_timeout_s,
                "seconds after a tap's result to wait for its prediction",
            ),
            'retry_delay_s': self._live(
                'retry_delay_s',
                timeouts.retry_delay_s,
                'seconds before retrying a failed tap',
            ),
            'max_tap_retries': self._live(
                'max_tap_retries',
                timeouts.max_tap_retries,
                'retries of a failed tap (or a missing prediction) before giving up the episode',
            ),
        }
        self.tap_depth = declare(self, 'tap_depth', 0.004, 'indentation below the crest, m')
        self.approach_height = declare(
            self, 'approach_height', 0.001, 'start of the press above the crest, m'
        )
        workspace = declare(
            self,
            'workspace',
            [-0.33, 0.33, -0.10, 0.10],
            'tap targets must lie in this work-frame box x_lo, x_hi, y_lo, y_hi (m)',
        )
        yaw = declare(
            self,
            'yaw_limits',
            [-math.pi / 2, math.pi / 2],
            'tap yaw limits, rad (the models are trained on +/-90 deg)',
        )
        self.episode_source = declare(
            self,
            'episode_source',
            'random',
            "'random': each episode starts at a random stimulus and offset (simulation); "
            "'current': at the robot's pose on /robot/pose",
        )
        self.stimuli = list(
            declare(self, 'stimuli', list(range(1, 10)), 'stimuli random episodes start over')
        )
        self.position_range_mm = declare(
            self, 'position_range_mm', 15.0, 'random start: +/- offset from the crest, mm'
        )
        self.orientation_range_deg = declare(
            self, 'orientation_range_deg', 90.0, 'random start: +/- yaw, deg'
        )
        seed = declare(self, 'seed', 0, 'seed of random starts and re-tap draws', read_only=True)
        self.ambiguity_path = declare(
            self,
            'ambiguity_map',
            '',
            'JSON ambiguity map of the trained models (the active policy needs it)',
            read_only=True,
        )
        scene = declare(
            self, 'scene', '', 'stimulus plate file (default tactile_ws/params/sim_scene.yaml)'
        )
        self.predictor_status_topic = declare(
            self,
            'predictor_status_topic',
            '/predictor/status',
            "the predictor's ~/status: ~/start is refused while it says models_loaded false",
            read_only=True,
        )
        status_topics = {
            'robot': declare(
                self,
                'bridge_status_topic',
                '/bridge/status',
                "the bridge's ~/status: no episode starts while it says not connected",
                read_only=True,
            ),
            'camera': declare(
                self,
                'tracker_status_topic',
                '/tracker/status',
                "the tracker's ~/status: no episode starts while it counts no camera frames",
                read_only=True,
            ),
            'predictor': self.predictor_status_topic,
        }
        self.fault_wait_s = declare(
            self,
            'fault_wait_s',
            300.0,
            'seconds to wait for a missing robot, camera or predictor before giving up the '
            'running and queued episodes with the reason',
            value_range=(0.1, 86400.0),
        )
        silence = declare(
            self,
            'status_silence_s',
            5.0,
            'a node whose ~/status has been silent this long (after one was heard) is missing',
            value_range=(0.1, 3600.0),
        )
        self.plate = Plate.load(scene or None)  # PlateError is a ValueError: exit code 2
        if len(workspace) != 4 or len(yaw) != 2:
            raise ValueError('workspace needs 4 values and yaw_limits 2')
        if not -math.pi / 2 <= yaw[0] < yaw[1] <= math.pi / 2:
            raise ValueError(
                'yaw_limits must be an interval inside [-pi/2, pi/2] (the label range)'
            )
        blocks = tuple(self.plate.block(k) for k in range(1, N_STIMULI + 1))
        self.limits = TargetLimits(tuple(workspace), tuple(yaw), blocks)
        if self.episode_source not in ('random', 'current'):
            raise ValueError(
                f"episode_source must be 'random' or 'current', not {self.episode_source!r}"
            )
        try:
            self.stimuli = [self.plate.check_stimulus(k) for k in self.stimuli]
        except PlateError as error:
            raise ValueError(f'stimuli: {error}') from error
        if not self.stimuli:
            raise ValueError('stimuli must name at least one stimulus')
        self.ambiguity = None
        if self.ambiguity_path:
            try:
                self.ambiguity = AmbiguityMap.load(self.ambiguity_path)
            except AmbiguityMapError as error:
                raise ValueError(str(error)) from error
        self.settings = self._policy_settings({})
        self.settings.validate()
        self._check_active(self.settings)
        self.timeouts = Timeouts(**self._timeout_values)
        self.timeouts.validate()
        self._live_ready = True

        self.rng = np.random.default_rng(seed if seed else None)
        self.health = HealthCounters()
        self.readiness = Readiness()
        for name, topic in status_topics.items():
            self.readiness.require(name, silence, topic)
        self.readiness.require('tap_server', source=topics.ROBOT_TAP_ACTION)
        self.fault_wait = FaultWait(self.fault_wait_s)
        self.guard = CallbackGuard(
            self.health, self.get_logger().error, on_error=self._on_internal_error
        )
        self.queue: deque = deque()
        self.runner: EpisodeRunner | None = None
        #: The episode taken from the queue and not yet decided (also while its runner starts).
        self.active_episode: int | None = None
        #: Tap ids heard of (AT_DEPTH, tap results), oldest first; predictions held until the
        #: awaited tap's id is known (tap id -> message or refusal text).
        self.known_taps: dict = {}
        self.held: dict = {}
        #: The predictor's last ~/status: (models_loaded, message), None until one is heard.
        self.predictor_state: tuple | None = None
        self.next_episode = 1
        self.goal_seq = 0
        self.goal_active = False
        self.goal_sent_at = 0.0
        self.goal_handle = None
        self.robot_pose: Pose2D | None = None
        self.at_depth_at: dict = {}
        self.latency = {
            'reaction': deque(maxlen=LATENCY_WINDOW),
            'at_depth_to_prediction': deque(maxlen=LATENCY_WINDOW),
        }
        self.counts = {
            'episodes': 0,
            'accepted': 0,  # localised + flat
            'localised': 0,
            'flat': 0,
            'given_up': 0,
            'taps': 0,
            'failures': 0,  # every failed attempt: tap failed or timed out, no prediction
            'tap_timeouts': 0,
            'prediction_timeouts': 0,
            'fault_waits': 0,  # times the episodes waited for a missing dependency
            'given_up_in_fault': 0,  # episodes given up after fault_wait_s
        }
        self.last_event = 'idle'
        self.failures_seen = 0

        guard = self.guard.wrap
        self.decision_pub = self.create_publisher(Decision, topics.DECISION, EVENT_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.tap_client = ActionClient(self, Tap, topics.ROBOT_TAP_ACTION)
        self.create_subscription(
            TactilePrediction,
            topics.PREDICTION,
            guard('prediction', self._on_prediction),
            EVENT_QOS,
        )
        self.create_subscription(
            TapEvent, topics.ROBOT_TAP_EVENT, guard('tap event', self._on_tap_event), EVENT_QOS
        )
        self.create_subscription(
            PoseStamped, topics.ROBOT_POSE, guard('pose', self._on_pose), EVENT_QOS
        )
        problems = {
            'robot': bridge_problem,
            'camera': tracker_problem,
            'predictor': predictor_problem,
        }
        for name, topic in status_topics.items():
            self.create_subscription(
                DiagnosticStatus,
                topic,
                guard(f'{name} status', self._status_reader(name, problems[name])),
                STATUS_QOS,
            )
        self.create_service(
            StartEpisodes, '~/start', guard('start', self._on_start, fallback=self._start_failed)
        )
        self.create_timer(0.02, guard('tick', self._tick))
        self.create_timer(1.0, guard('status', self._publish_status))
        trust = getattr(self.ambiguity, 'trust', None)
        trust = (
            f'trust calibrated on {trust.n_taps} held-out taps'
            if trust is not None
            else 'no trust calibration (ambiguity_map --held-out makes one): plain entropy rule'
        )
        self.get_logger().info(
            f'decision node ready: policy {self.settings.policy}, quantities '
            f'{list(self.settings.quantities)}, max_taps {self.settings.max_taps}, {trust}; '
            f'call {self.resolve_service_name("~/start")} to run episodes'
        )

    # -- parameters ------------------------------------------------------------------------

    def _declare_policy_params(self, d: PolicySettings) -> None:
        self._policy_values = {
            'policy': self._live('policy', d.policy, f'one of {list(POLICIES)}'),
            'quantities': self._live(
                'quantities', list(d.quantities), 'quantities whose entropy must be low'
            ),
            'max_taps': self._live('max_taps', d.max_taps, 'taps per episode before giving up'),
            'retap_region_mm': self._live(
                'retap_region_mm',
                d.region_mm,
                're-taps lie within +/- this of the start across the ridge, mm',
            ),
            'retap_region_deg': self._live(
                'retap_region_deg', d.region_deg, 're-taps: +/- yaw from the start, deg'
            ),
            'trusted_range_mm': self._live(
                'trusted_range_mm',
                d.trusted_range_mm,
                'fused/active: re-tap only where the next tap is, by the posterior, more likely '
                'than not within +/- this of the crest (mm; inside the training range)',
            ),
            'active_region_mm': self._live(
                'active_region_mm',
                d.active_region_mm,
                'active: the moves across the ridge it chooses among, +/- this from the start, mm',
            ),
            'flat_outcome': self._live(
                'flat_outcome',
                d.flat_outcome,
                "end an episode as 'flat' (nothing to localise: accepted, no position claimed) "
                'when the surface is the flat stimulus with probability >= flat_threshold',
            ),
            'flat_threshold': self._live(
                'flat_threshold',
                d.flat_threshold,
                'probability of a flat surface (0.5 to 1) that ends an episode as flat',
            ),
            'trust_risk': self._live(
                'trust_risk',
                d.trust_risk,
                "fused/active, with the map's trust calibration: accept only at entropies whose "
                "held-out taps in the estimate's region were wrong at most this often (1: off)",
            ),
        }
        paper = default_thresholds()
        for q in QUANTITIES:
            self._policy_values[f'threshold.{q}'] = self._live(
                f'threshold.{q}',
                paper[q],
                f'paper policy: accept when the tap entropy of {q} is at most this, nats '
                '(paper units mm/deg/LROC)',
            )
            self._policy_values[f'fused_threshold.{q}'] = self._live(
                f'fused_threshold.{q}',
                paper[q] + HUBER_GAP,
                f'fused/active: accept when the posterior entropy of {q} is at most this, nats',
            )

    def _policy_settings(self, changes: dict) -> PolicySettings:
        values = {**self._policy_values, **changes}
        return PolicySettings(
            policy=str(values['policy']),
            quantities=tuple(values['quantities']),
            thresholds={q: float(values[f'threshold.{q}']) for q in QUANTITIES},
            fused_thresholds={q: float(values[f'fused_threshold.{q}']) for q in QUANTITIES},
            max_taps=int(values['max_taps']),
            region_mm=float(values['retap_region_mm']),
            region_deg=float(values['retap_region_deg']),
            trusted_range_mm=float(values['trusted_range_mm']),
            active_region_mm=float(values['active_region_mm']),
            flat_outcome=bool(values['flat_outcome']),
            flat_threshold=float(values['flat_threshold']),
            trust_risk=float(values['trust_risk']),
        )

    def _check_active(self, settings: PolicySettings) -> None:
        if settings.policy == 'active' and self.ambiguity is None:
            raise ValueError("the active policy needs the 'ambiguity_map' parameter (a file)")

    def _live(self, name: str, default, description: str):
        """A parameter that takes effect at the next decision when set (ros2 param set)."""
        return declare(
            self,
            name,
            default,
            description,
            validate=lambda value: self._check_live(),
            on_change=lambda value: self._apply_live(name, value),
        )

    def _check_live(self) -> None:
        """ValueError unless the policy and timeouts, as they will be after the set, are valid."""
        if not self._live_ready:
            return  # start values: checked together once all are declared
        settings = self._policy_settings(
            {name: pending_value(self, name) for name in POLICY_PARAMS}
        )
        settings.validate()
        self._check_active(settings)
        Timeouts(**{name: pending_value(self, name) for name in TIMEOUT_PARAMS}).validate()

    def _apply_live(self, name: str, value) -> None:
        if name in POLICY_PARAMS:
            self._policy_values[name] = value
            self.settings = self._policy_settings({})
        else:
            self._timeout_values[name] = value
            # The running episode holds this object: change it in place.
            setattr(self.timeouts, name, value)

    # -- episodes ----------------------------------------------------------------------------

    def _on_start(self, request, response):
        count = max(1, int(request.episodes))
        if self.predictor_state is not None and self.predictor_state[0] == 'false':
            response.accepted = False
            response.message = (
                f'refused while the predictor cannot answer taps '
                f'({self.predictor_status_topic}): {self.predictor_state[1]}'
            )
            return response
        if self.runner is not None or self.queue:
            response.accepted = False
            response.message = (
                f'episode {self.runner.episode if self.runner else self.next_episode} '
                f'is running with {len(self.queue)} queued; wait for them'
            )
            return response
        if self.episode_source == 'current':
            if self.robot_pose is None:
                response.accepted = False
                response.message = f'no robot pose on {topics.ROBOT_POSE} yet'
                return response
            starts = [self.robot_pose] * count
        else:
            # In plate order, so the arm crosses the plate once per batch, not once per episode.
            starts = sorted((self._random_start() for _ in range(count)), key=lambda s: s.x)
        response.first_episode = self.next_episode
        for start in starts:
            self.queue.append((self.next_episode, start))
            self.next_episode += 1
        response.accepted = True
        response.message = f'{count} episode(s) queued, policy {self.settings.policy}'
        response.start_x = [s.x for s in starts]
        response.start_y = [s.y for s in starts]
        response.start_theta = [s.theta for s in starts]
        return response

    def _start_failed(self, request, response):
        response.accepted = False
        response.message = 'internal error while starting episodes (see the log); none queued'
        return response

    def _status_reader(self, name: str, problem):
        """A status topic's callback: what the node says goes to the readiness."""

        def read(message: DiagnosticStatus) -> None:
            values = {kv.key: kv.value for kv in message.values}
            self.readiness.report(name, problem(values, message.message))
            if name == 'predictor' and 'models_loaded' in values:
                self.predictor_state = (values['models_loaded'].strip().lower(), message.message)

        return read

    def _wait_out_faults(self) -> str:
        """What is missing ('' when nothing); past ``fault_wait_s`` of waiting, the running and
        queued episodes are given up with it."""
        self.readiness.report(
            'tap_server',
            '' if self.tap_client.server_is_ready() else 'no Tap action server (bridge down?)',
        )
        missing = self.readiness.summary()
        busy = self.runner is not None or bool(self.queue)
        was_waiting = self.fault_wait.since is not None
        self.fault_wait.update(bool(missing) and busy)
        if self.fault_wait.since is not None and not was_waiting:
            self.counts['fault_waits'] += 1
            self.get_logger().warning(f'waiting for: {missing}')
            self._publish_status()
        elif was_waiting and self.fault_wait.since is None:
            self.get_logger().info('nothing missing any more: the episodes go on')
        if not self.fault_wait.exceeded:
            return missing
        reason = f'waited {self.fault_wait_s:g} s (fault_wait_s) for: {missing}'
        if self.runner is not None:
            self.counts['given_up_in_fault'] += 1
            self._dispatch(self.runner.abandon(reason))
        while self.queue:
            episode, start = self.queue.popleft()
            self.active_episode = episode
            self.runner = self._runner(episode, start)
            self.counts['episodes'] += 1
            self.counts['given_up_in_fault'] += 1
            self._dispatch(self.runner.abandon(f'{reason} (before its first tap)'))
        self.fault_wait.update(False)
        return missing

    def _runner(self, episode: int, start: Pose2D) -> EpisodeRunner:
        return EpisodeRunner(
            episode,
            start,
            lambda: self.settings,
            self.limits,
            self.timeouts,
            self.rng,
            self.ambiguity,
            # deadlines and retry delays on the rig's time (simulated under use_sim_time);
            # the latency figures stay wall-clock
            clock=lambda: rig_now(self.get_clock()),
            unavailable=self.readiness.summary,
        )

    def _random_start(self) -> Pose2D:
        stimulus = int(self.rng.choice(self.stimuli))
        offset = self.rng.uniform(-self.position_range_mm, self.position_range_mm) * 1e-3
        yaw = math.radians(
            self.rng.uniform(-self.orientation_range_deg, self.orientation_range_deg)
        )
        return Pose2D(self.plate.crest_x(stimulus) + offset, 0.0, yaw)

    def _tick(self) -> None:
        if (
            self.goal_active
            and rig_now(self.get_clock()) - self.goal_sent_at > self.timeouts.tap_timeout_s
        ):
            # A goal whose result never came (the episode has timed it out): stop waiting.
            if self.goal_handle is not None:
                self.goal_handle.cancel_goal_async()
            self.goal_active = False
        if self.held and not self._awaiting_id():
            self._release_held()
        missing = self._wait_out_faults()
        if self.runner is None and self.queue and not self.goal_active and not missing:
            episode, start = self.queue.popleft()
            self.active_episode = episode
            self.runner = self._runner(episode, start)
            self.counts['episodes'] += 1
            self.failures_seen = 0
            self._dispatch(self.runner.begin())
        if self.runner is not None:
            self._dispatch(self.runner.poll())

    def _dispatch(self, actions) -> None:
        runner = self.runner
        if runner is not None:
            for failure in runner.failures[self.failures_seen :]:
                self.counts['failures'] += 1
                if failure.startswith('no tap result'):
                    self.counts['tap_timeouts'] += 1
                elif failure.startswith('no prediction'):
                    self.counts['prediction_timeouts'] += 1
                self.get_logger().warning(f'episode {runner.episode}: {failure}')
            self.failures_seen = len(runner.failures)
        for action in actions:
            if isinstance(action, SendTap):
                self._send_tap(action)
        if runner is not None and runner.ready_at is not None:
            self.latency['reaction'].append(time.monotonic() - runner.ready_at)
            runner.ready_at = None
        if runner is not None and runner.done:
            self._publish_decision(runner)
            self.runner = None

    def _send_tap(self, action: SendTap) -> None:
        if self.goal_active and self.goal_handle is not None:
            self.goal_handle.cancel_goal_async()  # a timed-out goal: stop it before the retry
        self.goal_seq += 1
        seq = self.goal_seq
        self.goal_active = True
        self.goal_sent_at = rig_now(self.get_clock())
        self.goal_handle = None
        self.counts['taps'] += 1
        self.last_event = (
            f'episode {action.episode}: tap at {action.move[0]:+.1f} mm, '
            f'{action.move[1]:+.1f} deg from the start (attempt {action.attempt + 1})'
        )
        self._publish_status()
        if not self.tap_client.server_is_ready():
            self._tap_finished(seq, False, 0, f'no Tap action server on {topics.ROBOT_TAP_ACTION}')
            return
        goal = Tap.Goal(
            x=action.pose.x,
            y=action.pose.y,
            theta=action.pose.theta,
            depth=float(self.tap_depth),
            approach_height=float(self.approach_height),
        )
        future = self.tap_client.send_goal_async(goal)
        future.add_done_callback(
            self.guard.wrap('tap goal', lambda f: self._on_goal_response(seq, f))
        )

    def _on_goal_response(self, seq: int, future) -> None:
        handle = future.result()
        if seq != self.goal_seq:
            return
        if handle is None or not handle.accepted:
            self._tap_finished(seq, False, 0, 'goal rejected by the bridge (busy or not ready)')
            return
        self.goal_handle = handle
        handle.get_result_async().add_done_callback(
            self.guard.wrap('tap result', lambda f: self._on_goal_result(seq, f))
        )

    def _on_goal_result(self, seq: int, future) -> None:
        wrapped = future.result()
        if wrapped is None:
            self._tap_finished(seq, False, 0, 'no result from the bridge')
            return
        result = wrapped.result
        self._tap_finished(seq, bool(result.success), int(result.tap_id), result.message)

    def _tap_finished(self, seq: int, success: bool, tap_id: int, message: str) -> None:
        if seq == self.goal_seq:
            self.goal_active = False
        if success:
            self._learn_tap(tap_id)
        if self.runner is not None and seq == self.goal_seq:
            self._dispatch(self.runner.on_tap_result(success, tap_id, message))
        self._release_held()

    def _on_tap_event(self, message: TapEvent) -> None:
        if message.phase == TapEvent.AT_DEPTH:
            tap_id = int(message.tap_id)
            self._learn_tap(tap_id)
            self.at_depth_at[tap_id] = time.monotonic()
            while len(self.at_depth_at) > 100:
                self.at_depth_at.pop(next(iter(self.at_depth_at)))
            if self.runner is not None and self.goal_active:
                self._dispatch(self.runner.on_tap_id(tap_id))
            self._release_held()

    def _on_pose(self, message: PoseStamped) -> None:
        yaw = yaw_of(message.pose.orientation)
        self.robot_pose = Pose2D(message.pose.position.x, message.pose.position.y, yaw)

    # -- predictions -------------------------------------------------------------------------

    def _on_prediction(self, message: TactilePrediction) -> None:
        tap_id = int(message.tap_id)
        try:
            # Each quantity's period: the models' (recorded in the map), else the default.
            periods = self.ambiguity.periods if self.ambiguity else None
            mixtures = prediction_mixtures(message.estimates, self.settings.quantities, periods)
        except PredictionRefused as refused:
            self._refuse(tap_id, refused.reason, str(refused))
            return
        if tap_id in self.known_taps:
            self._use(tap_id, mixtures)
        elif self._awaiting_id():
            self._hold(tap_id, mixtures)  # perhaps the awaited tap's: AT_DEPTH may come later
        else:
            self._refuse_unknown(tap_id)

    def _awaiting_id(self) -> bool:
        """Whether the episode's tap is in flight and its id not known yet."""
        runner = self.runner
        return runner is not None and runner.state == 'tapping' and runner.tap_id is None

    def _learn_tap(self, tap_id: int) -> None:
        self.known_taps[tap_id] = None
        while len(self.known_taps) > MAX_KNOWN_TAPS:
            self.known_taps.pop(next(iter(self.known_taps)))

    def _hold(self, tap_id: int, item) -> None:
        """Keep a prediction (mixtures) or a refusal (text) until the awaited tap's id is known."""
        self.held[tap_id] = item
        while len(self.held) > MAX_HELD:
            oldest = next(iter(self.held))
            if not isinstance(self.held.pop(oldest), str):
                self._refuse_unknown(oldest)

    def _release_held(self) -> None:
        """Once no tap id is awaited: use, fail the tap of, or refuse each held prediction."""
        if self._awaiting_id():
            return
        held, self.held = self.held, {}
        for tap_id, item in held.items():
            if isinstance(item, str):  # a refusal, counted when it came
                self._fail_tap(tap_id, item)
            elif tap_id in self.known_taps:
                self._use(tap_id, item)
            else:
                self._refuse_unknown(tap_id)

    def _refuse_unknown(self, tap_id: int) -> None:
        self._refuse(
            tap_id,
            'unknown_tap',
            'no AT_DEPTH event or tap result has this id (a stale, replayed or foreign tap?)',
        )

    def _refuse(self, tap_id: int, reason: str, detail: str) -> None:
        """Count a refused prediction; for the awaited tap it is a failed attempt."""
        why = f'prediction for tap {tap_id} refused ({reason}: {detail})'
        if self.health.reject(f'prediction.{reason}'):
            self.get_logger().warning(why)
        if reason == 'unknown_tap':
            return
        if self._awaiting_id() and tap_id not in self.known_taps:
            self._hold(tap_id, why)
        else:
            self._fail_tap(tap_id, why)

    def _fail_tap(self, tap_id: int, why: str) -> None:
        """For the awaited tap, a refused prediction is a failed attempt (the core decides)."""
        if self.runner is not None:
            self._dispatch(self.runner.on_prediction_refused(tap_id, why))
            self._publish_status()

    def _use(self, tap_id: int, mixtures: dict) -> None:
        """A whole prediction for a tap the node has heard of."""
        self.health.accept('predictions')
        if tap_id in self.at_depth_at:
            self.latency['at_depth_to_prediction'].append(
                time.monotonic() - self.at_depth_at.pop(tap_id)
            )
        if self.runner is None:
            return
        self.last_event = f'episode {self.runner.episode}: prediction for tap {tap_id}: ' + (
            ', '.join(
                f'{name} {m.mode()[0]:+.2f} (H {m.entropy()[0]:.2f})'
                for name, m in mixtures.items()
            )
        )
        self._dispatch(self.runner.on_prediction(tap_id, mixtures))
        self._publish_status()

    # -- decisions ---------------------------------------------------------------------------

    def _publish_decision(self, runner: EpisodeRunner) -> None:
        message, dropped = decision_message(runner.outcome)
        for _name in dropped:
            self.health.reject('non_finite_estimate')
        self._send_decision(message)

    def _on_internal_error(self, callback: str, error: Exception) -> None:
        """An exception in an episode's callback: the episode ends with a stated give-up."""
        if callback not in EPISODE_CALLBACKS or self.active_episode is None:
            return
        runner, self.runner = self.runner, None
        message = Decision(
            tap_ids=[int(t.tap_id) for t in runner.taps] if runner else [],
            accepted=False,
            outcome=Decision.OUTCOME_GAVE_UP,
            reason=(
                f'episode {self.active_episode} ({self.settings.policy}): gave up: internal '
                f'error in the {callback} callback ({type(error).__name__}: {error}; see the log)'
            ),
        )
        message.header.frame_id = 'episode'
        self._send_decision(message)

    def _send_decision(self, message: Decision) -> None:
        self.active_episode = None
        outcome = outcome_name(message)
        self.counts['given_up' if outcome == 'gave_up' else 'accepted'] += 1
        if outcome != 'gave_up':
            self.counts[outcome] += 1
        message.header.stamp = self.get_clock().now().to_msg()
        self.decision_pub.publish(message)
        self.last_event = message.reason
        # rclpy ties a severity to each logging call site: one call per severity.
        if message.accepted:
            self.get_logger().info(message.reason)
        else:
            self.get_logger().warning(message.reason)
        self._publish_status()

    def _publish_status(self) -> None:
        level = 'ok'
        missing = self.readiness.summary()
        if self.runner is None and not self.queue:
            state = 'idle'
        else:
            state = (
                f'episode {self.runner.episode}: {self.runner.state}'
                if self.runner
                else 'starting'
            )
            if missing:
                state = f'{state}; waiting for: {missing}'
        values = {
            'state': state,
            'policy': self.settings.policy,
            'last_event': self.last_event,
            'queued': len(self.queue),
            **{f'count.{k}': v for k, v in self.counts.items()},
            **self.health.snapshot(),
        }
        if self.runner is not None:
            values['episode.taps'] = len(self.runner.taps)
            values['episode.failures'] = '; '.join(self.runner.failures[-3:])
        for name, samples in self.latency.items():
            for key, value in percentiles_ms(list(samples)).items():
                values[f'latency_ms.{name}.{key}'] = value
        if self.predictor_state is not None:
            values['predictor.models_loaded'] = self.predictor_state[0]
        values['waiting_for'] = missing
        values['fault_wait_s'] = self.fault_wait_s
        if self.counts['failures'] or (self.predictor_state or ('',))[0] == 'false' or missing:
            level = 'warn'
        self.status_pub.publish(status_message(self.get_name(), level, state, values))


def main(args=None) -> int:
    return spin_node(DecisionNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
