"""predictor node: TapObservation in, TactilePrediction (one estimate per quantity) out.

Subscribes ``/tactip/tap`` (tactile_msgs/TapObservation, reliable) and
publishes ``/tactip/prediction`` (tactile_msgs/TactilePrediction, reliable)
with the observation's stamp and tap_id, and ``~/status``
(diagnostic_msgs/DiagnosticStatus, every ``status_period_s``) with the counts
of accepted and rejected taps by reason. All logic is in ``predictor_core``.

Parameters (read-only):
  models           model files or directories, comma-separated (default: models/ of the workspace)
  threads          torch CPU threads (default 1: lowest latency for one tap)
  status_period_s  seconds between ~/status messages

A missing or mismatched model stops the node at start with the reason (exit 2).
"""

from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from tactile_common.health import HealthCounters
from tactile_common.node_support import declare, spin_node, status_message
from tactile_common.qos import EVENT_QOS, STATUS_QOS

from tactile_common import topics
from tactile_msgs.msg import GaussianMixture, QuantityEstimate, TactilePrediction, TapObservation

from .model_file import ModelFileError
from .predictor_core import Estimate, InputRejected, PredictorCore


def default_models_path() -> str:
    """models/ at the workspace root (TACTILE_WS_ROOT, else the source tree this file is in)."""
    root = os.environ.get('TACTILE_WS_ROOT')
    if root and (Path(root) / 'models').is_dir():
        return str(Path(root) / 'models')
    return str(Path(__file__).resolve().parents[3] / 'models')


def estimate_message(estimate: Estimate) -> QuantityEstimate:
    return QuantityEstimate(
        name=estimate.name,
        unit=estimate.unit,
        mode=estimate.mode,
        mean=estimate.mean,
        std=estimate.std,
        entropy=estimate.entropy,
        mixture=GaussianMixture(
            weights=estimate.weights.tolist(),
            means=estimate.means.tolist(),
            sigmas=estimate.sigmas.tolist(),
        ),
    )


class PredictorNode(Node):
    """Thin ROS wrapper around PredictorCore."""

    def __init__(self, **kwargs):
        super().__init__('predictor', **kwargs)
        models = declare(
            self,
            'models',
            default_models_path(),
            'model files or directories (every *.pt), comma-separated; one model per quantity',
            read_only=True,
        )
        threads = declare(self, 'threads', 1, 'torch CPU threads for inference', read_only=True)
        self._status_period = declare(
            self, 'status_period_s', 1.0, 'seconds between ~/status messages', read_only=True
        )
        if threads < 1:
            raise ValueError(f'threads must be >= 1, got {threads}')
        if self._status_period <= 0:
            raise ValueError(f'status_period_s must be > 0, got {self._status_period}')
        torch.set_num_threads(threads)
        try:
            self._core = PredictorCore.from_paths(models)
        except ModelFileError as error:
            raise ValueError(f'predictor cannot start: {error}') from None
        self._health = HealthCounters()
        self._latency = deque(maxlen=200)
        self._last_tap_id = None
        self._rejected_at_last_status = 0
        self._pub = self.create_publisher(TactilePrediction, topics.PREDICTION, EVENT_QOS)
        self._pub_status = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.create_subscription(TapObservation, topics.TAP_OBSERVATION, self._on_tap, EVENT_QOS)
        self.create_timer(self._status_period, self._publish_status)
        quantities = ', '.join(
            f'{name} ({model.kind})' for name, model in self._core.models.items()
        )
        self.get_logger().info(f'predicting {quantities} from {self._core.model_id}')

    def _on_tap(self, msg: TapObservation) -> None:
        started = time.perf_counter()
        try:
            x = self._core.check(np.frombuffer(msg.displacement, dtype=np.float32))
        except InputRejected as rejected:
            if self._health.reject(rejected.reason):
                self.get_logger().warning(f'tap {msg.tap_id} rejected: {rejected}')
            return
        (estimates,) = self._core.estimates(x)
        self._pub.publish(
            TactilePrediction(
                header=msg.header,
                tap_id=msg.tap_id,
                model_id=self._core.model_id,
                estimates=[estimate_message(e) for e in estimates],
            )
        )
        self._health.accept('taps')
        self._last_tap_id = msg.tap_id
        self._latency.append(time.perf_counter() - started)

    def _publish_status(self) -> None:
        latency_ms = np.array(self._latency) * 1e3
        values = {
            'models': self._core.model_id,
            'input_length': self._core.input_length,
            'last_tap_id': '' if self._last_tap_id is None else self._last_tap_id,
            'predict_ms_median': f'{np.median(latency_ms):.3f}' if len(latency_ms) else 'nan',
            'predict_ms_max': f'{latency_ms.max():.3f}' if len(latency_ms) else 'nan',
            **self._health.snapshot(),
        }
        rejected = self._health.total_rejected
        level = 'warn' if rejected > self._rejected_at_last_status else 'ok'
        self._rejected_at_last_status = rejected
        text = f'{sum(self._health.accepted.values())} taps predicted, {rejected} rejected'
        self._pub_status.publish(status_message(self.get_name(), level, text, values))


def main(args=None):
    return spin_node(lambda: PredictorNode(), args)


if __name__ == '__main__':
    main()
