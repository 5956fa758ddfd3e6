"""A fake bridge and predictor for decision_node tests (a plain module shared by them).

The fake bridge serves /robot/tap: for each goal it publishes AT_DEPTH with a
fresh tap id, the fake predictor answers with a prediction made from the
goal (the truth is the episode's start pose), and the goal succeeds (or
fails, as each test asks). ``respond`` replaces the predictor's answer.
"""

import math
import threading
from pathlib import Path

from rclpy.action import ActionServer
from rclpy.parameter import Parameter

ROOT = Path(__file__).resolve().parents[2]
SCENE = str(ROOT / 'tactile_ws/params/sim_scene.yaml')


class FakeRig:
    """Bridge + predictor stand-in: records goals, answers as ``mode`` says."""

    def __init__(self, ros, plate):
        from tactile_common.qos import EVENT_QOS

        from tactile_msgs.action import Tap
        from tactile_msgs.msg import Decision, TactilePrediction, TapEvent

        self.plate = plate
        self.node = ros.node('fake_rig')
        self.goals = []
        self.decisions = []
        self.mode = 'sharp'  # 'sharp' | 'aliased' | 'silent' | 'fail' | 'hang'
        #: (rig, goal, tap_id) -> None: publishes what it likes instead of the predictor.
        self.respond = None
        #: Tap ids whose goal fails as in 'fail' mode (the controller going away mid-tap), and
        #: (rig, tap_id) -> None called as each goal starts.
        self.fail_taps = set()
        self.on_goal = None
        self.tap_id = 0
        self.lock = threading.Lock()
        self.event_pub = self.node.create_publisher(TapEvent, '/robot/tap_event', EVENT_QOS)
        self.prediction_pub = self.node.create_publisher(
            TactilePrediction, '/tactip/prediction', EVENT_QOS
        )
        self.node.create_subscription(
            Decision, '/tactip/decision', self.decisions.append, EVENT_QOS
        )
        self.server = ActionServer(
            self.node, Tap, '/robot/tap', self.execute, handle_accepted_callback=self.accepted
        )
        self.hung = []
        self._types = (Tap, TactilePrediction, TapEvent)

    def accepted(self, handle):
        if self.mode == 'hang':  # accepted, never executed: no result ever comes
            self.hung.append(handle)
            return
        handle.execute()

    def at_depth(self, tap_id):
        _, _, TapEvent = self._types
        self.event_pub.publish(TapEvent(tap_id=tap_id, phase=TapEvent.AT_DEPTH))

    def execute(self, handle):
        Tap, _, _ = self._types
        goal = handle.request
        with self.lock:
            self.tap_id += 1
            tap_id = self.tap_id
            self.goals.append(goal)
        result = Tap.Result(tap_id=tap_id)
        if self.on_goal is not None:
            self.on_goal(self, tap_id)
        if self.mode == 'fail' or tap_id in self.fail_taps:
            handle.abort()
            result.message = 'connection lost during the move to tap approach pose'
            return result
        if self.respond is not None:
            self.respond(self, goal, tap_id)
        else:
            self.at_depth(tap_id)
            if self.mode != 'silent':
                self.prediction_pub.publish(self.prediction(goal, tap_id))
        handle.succeed()
        result.success = True
        return result

    def prediction(self, goal, tap_id):
        from tactile_msgs.msg import GaussianMixture, QuantityEstimate, TactilePrediction

        label = self.plate.label(goal.x, goal.theta)
        p, o = label.position_mm * 1e-3, math.radians(label.orientation_deg)
        if self.mode == 'aliased':  # which side of the crest? both equally likely
            position = GaussianMixture(
                weights=[0.5, 0.5], means=[-0.012, 0.012], sigmas=[0.002] * 2
            )
        else:
            position = GaussianMixture(weights=[1.0], means=[p], sigmas=[0.0003])
        return TactilePrediction(
            tap_id=tap_id,
            model_id='fake',
            estimates=[
                QuantityEstimate(name='position', unit='m', mixture=position),
                QuantityEstimate(
                    name='orientation',
                    unit='rad',
                    mixture=GaussianMixture(weights=[1.0], means=[o], sigmas=[0.02]),
                ),
            ],
        )


def make_rig(ros, **params):
    """A DecisionNode (quick retries, seed 3, ``params`` on top) and a FakeRig beside it."""
    from sequential_decision.decision_node import DecisionNode
    from tactile_common.plate import Plate

    overrides = [
        Parameter('scene', value=SCENE),
        Parameter('seed', value=3),
        Parameter('retry_delay_s', value=0.1),
        Parameter('prediction_timeout_s', value=0.5),
        *(Parameter(k, value=v) for k, v in params.items()),
    ]
    node = ros.add(DecisionNode(context=ros.context, parameter_overrides=overrides))
    fake = FakeRig(ros, Plate.load(SCENE))
    fake.decision = node
    # Episodes sent before the node has discovered the fake's action server fail with "no Tap
    # action server" (on a loaded machine, longer than the quick retries above).
    ros.wait_for(node.tap_client.server_is_ready, timeout=10)
    return fake


def start(ros, rig_, episodes=1):
    """Call /decision/start; its response."""
    from tactile_msgs.srv import StartEpisodes

    client = rig_.node.create_client(StartEpisodes, '/decision/start')
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(StartEpisodes.Request(episodes=episodes))
    return ros.wait_for(lambda: future.done() and future.result(), timeout=10)
