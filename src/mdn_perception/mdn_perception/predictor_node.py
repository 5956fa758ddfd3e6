"""predictor node: TapObservation in, TactilePrediction (one estimate per quantity) out.

Subscribes ``/tactip/tap`` (tactile_msgs/TapObservation, EVENT_QOS: reliable,
keep-all) and publishes ``/tactip/prediction`` (tactile_msgs/TactilePrediction,
EVENT_QOS) with the observation's stamp and tap_id, and ``~/status``
(diagnostic_msgs/DiagnosticStatus, every ``status_period_s``) with
``models_loaded`` ('true'/'false'), the counts of predicted and refused taps by
reason, and gaps in the tap ids. All logic is in ``predictor_core``; no message
can stop the node (any exception is counted as 'internal_error').

Parameters:
  models           model files or directories, comma-separated (default: models/ of the
                   workspace). Live: ``ros2 param set /predictor models PATH`` loads PATH or
                   is refused with the reason (the old models stay).
  model_poll_s     seconds between looks at the models' files: models that appear are
                   loaded, changed ones reloaded (read-only)
  threads          torch and BLAS (numpy) CPU threads (read-only; default 1: lowest latency
                   for one tap, no waiting for a second BLAS thread on busy cores)
  status_period_s  seconds between ~/status messages (read-only)

With no model file yet the node starts, answers nothing (each tap counted as
'no_model') and says on ~/status how to make one; a corrupt, truncated,
mismatched or duplicated model at start stops it with the reason (exit 2).
"""

from __future__ import annotations

import os
import time
from array import array
from collections import deque
from pathlib import Path

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from tactile_common.node_support import declare, spin_node, status_message
from tactile_common.qos import EVENT_QOS, STATUS_QOS
from threadpoolctl import threadpool_limits

from tactile_common import topics
from tactile_msgs.msg import GaussianMixture, QuantityEstimate, TactilePrediction, TapObservation

from .model_file import ModelFileError
from .predictor_core import Estimate, ModelSource, NoModelYet, TapHandler


def default_models_path() -> str:
    """models/ at the workspace root (TACTILE_WS_ROOT, else the source tree this file is in)."""
    root = os.environ.get('TACTILE_WS_ROOT')
    if root:
        return str(Path(root) / 'models')
    return str(Path(__file__).resolve().parents[3] / 'models')


def fill_estimate(message: QuantityEstimate, estimate: Estimate) -> None:
    """Set every field of ``message`` from ``estimate``; arrays go in as array('d') (no
    per-value checks)."""
    message.name, message.unit = estimate.name, estimate.unit
    message.mode, message.mean = estimate.mode, estimate.mean
    message.std, message.entropy = estimate.std, estimate.entropy
    mixture = message.mixture
    mixture.weights = array('d', estimate.weights.tobytes())
    mixture.means = array('d', estimate.means.tobytes())
    mixture.sigmas = array('d', estimate.sigmas.tobytes())


class PredictionMessage:
    """One TactilePrediction filled again for each tap (publish converts it at once): with
    caches cold between taps, building its seven message objects anew took about 130 us,
    filling them 55 us."""

    def __init__(self):
        self.message = TactilePrediction()

    def fill(self, header, tap_id: int, model_id: str, estimates: list[Estimate]):
        message = self.message
        if len(message.estimates) != len(estimates):
            message.estimates = [QuantityEstimate(mixture=GaussianMixture()) for _ in estimates]
        message.header, message.tap_id, message.model_id = header, tap_id, model_id
        for field, estimate in zip(message.estimates, estimates, strict=True):
            fill_estimate(field, estimate)
        return message


class PredictorNode(Node):
    """Thin ROS wrapper around TapHandler and ModelSource."""

    def __init__(self, **kwargs):
        super().__init__('predictor', **kwargs)
        self._handler = TapHandler()
        self._source: ModelSource | None = None
        self._pending: tuple[ModelSource, object] | None = None
        self._starting = True
        declare(
            self,
            'models',
            default_models_path(),
            'model files or directories (every *.pt), comma-separated; one model per quantity;'
            ' a set loads them or is refused with the reason',
            validate=self._check_models,
            on_change=lambda _: self._use_pending(),
        )
        self._starting = False
        poll = declare(
            self,
            'model_poll_s',
            3.0,
            'seconds between looks at the model files (new ones loaded, changed ones reloaded)',
            value_range=(0.1, 3600.0),
        )
        threads = declare(
            self,
            'threads',
            1,
            'torch and BLAS (numpy) CPU threads for inference',
            value_range=(1, 256),
        )
        self._status_period = declare(
            self,
            'status_period_s',
            1.0,
            'seconds between ~/status messages',
            value_range=(0.01, 3600.0),
        )
        torch.set_num_threads(threads)
        threadpool_limits(threads, user_api='blas')
        self._latency = deque(maxlen=200)
        self._prediction = PredictionMessage()
        self._pub = self.create_publisher(TactilePrediction, topics.PREDICTION, EVENT_QOS)
        self._pub_status = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.create_subscription(TapObservation, topics.TAP_OBSERVATION, self._on_tap, EVENT_QOS)
        self.create_timer(self._status_period, self._publish_status)
        self.create_timer(poll, self._poll_models)
        self._use_pending()
        if self._handler.core is None:
            self.get_logger().warning(f'no model yet ({self._source.error}); waiting for one')
        self._logged_error = self._source.error

    def _check_models(self, spec: str) -> None:
        """Load ``spec`` (kept for ``_use_pending``); ValueError with the reason if it does
        not load. At start, a path with no model file yet is accepted: the node waits."""
        source = ModelSource(spec)
        try:
            core = source.load()
        except NoModelYet as error:
            if not self._starting:
                raise ValueError(str(error)) from None
            core = None
        except ModelFileError as error:
            raise ValueError(str(error)) from None
        self._pending = (source, core)

    def _use_pending(self) -> None:
        source, core = self._pending
        self._pending = None
        self._source = source
        if core is not None:
            self._install(core)

    def _install(self, core) -> None:
        self._handler.core = core
        quantities = ', '.join(f'{name} ({model.kind})' for name, model in core.models.items())
        spread = 'training input range' if core.spread_known else 'absolute bound only'
        self.get_logger().info(f'predicting {quantities} from {core.model_id} ({spread})')

    def _poll_models(self) -> None:
        try:
            core = self._source.load()
        except ModelFileError:
            core = None
        if core is not None:
            self._install(core)
        error = self._source.error
        if error and error != self._logged_error and self._handler.core is not None:
            self.get_logger().warning(f'models not reloaded, the loaded ones stay: {error}')
        self._logged_error = error

    def _on_tap(self, msg: TapObservation) -> None:
        started, started_cpu = time.perf_counter(), time.thread_time()
        handler = self._handler
        try:
            displacement = np.frombuffer(msg.displacement, dtype=np.float32)
            outcome = handler.handle(msg.tap_id, displacement, msg.n_markers)
            if outcome.estimates is not None:
                prediction = self._prediction.fill(
                    msg.header, msg.tap_id, handler.core.model_id, outcome.estimates
                )
                publishing = time.perf_counter()
                self._pub.publish(prediction)
                done = time.perf_counter()
                cpu = time.thread_time() - started_cpu
                self._latency.append((done - started, cpu, done - publishing))
        except Exception as error:  # never let one message stop the node
            outcome = handler.internal_error(error)
        if outcome.log:
            log = self.get_logger()
            (log.error if outcome.error else log.warning)(outcome.log)

    def _publish_status(self) -> None:
        level, text, values = self._handler.status(self._source)
        latency_ms = np.array(self._latency).reshape(-1, 3) * 1e3
        wall, cpu, publish = latency_ms.T
        for key, times, figure in (
            ('predict_ms_median', wall, np.median),
            ('predict_ms_max', wall, np.max),
            ('predict_cpu_ms_median', cpu, np.median),
            ('publish_ms_median', publish, np.median),
        ):
            values[key] = f'{figure(times):.3f}' if len(times) else 'nan'
        self._pub_status.publish(status_message(self.get_name(), level, text, values))


def main(args=None):
    return spin_node(lambda: PredictorNode(), args)


if __name__ == '__main__':
    main()
