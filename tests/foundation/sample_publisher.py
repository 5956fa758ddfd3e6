"""A test node: publishes a nested TactilePrediction at a set rate.

Used by the foundation tests (and by hand: ``python tests/foundation/sample_publisher.py``)
to exercise the ros2 verbs against a live publisher. Its parameter
``model_id`` goes into every message, so a ``param set`` shows in the echo.
"""

import math
import sys

from rclpy.node import Node
from tactile_common.node_support import declare, spin_node
from tactile_common.qos import EVENT_QOS

from tactile_msgs.msg import GaussianMixture, QuantityEstimate, TactilePrediction


class SamplePublisher(Node):
    def __init__(self, topic: str):
        super().__init__('sample_publisher')
        self.model_id = declare(
            self,
            'model_id',
            'sample-mdn',
            'model id written into each message',
            on_change=lambda value: setattr(self, 'model_id', value),
        )
        rate_hz = declare(
            self, 'rate_hz', 20.0, 'publishing rate in Hz', value_range=(0.1, 1000.0)
        )
        self.publisher = self.create_publisher(TactilePrediction, topic, EVENT_QOS)
        self.tap_id = 0
        self.create_timer(1.0 / rate_hz, self._publish)

    def _publish(self):
        self.tap_id += 1
        mixture = GaussianMixture(
            weights=[0.7, 0.3], means=[0.001, -0.012], sigmas=[0.0005, 0.002]
        )
        estimate = QuantityEstimate(
            name='position',
            unit='m',
            mode=0.001,
            mean=0.7 * 0.001 + 0.3 * -0.012,
            std=0.0061,
            entropy=-4.2,
            mixture=mixture,
        )
        orientation = QuantityEstimate(
            name='orientation',
            unit='rad',
            mode=math.pi / 4,
            mean=math.pi / 4,
            std=0.02,
            entropy=-2.1,
            mixture=GaussianMixture(weights=[1.0], means=[math.pi / 4], sigmas=[0.02]),
        )
        msg = TactilePrediction(
            tap_id=self.tap_id, model_id=self.model_id, estimates=[estimate, orientation]
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = 'tactip'
        self.publisher.publish(msg)


if __name__ == '__main__':
    topic = (
        sys.argv[1]
        if len(sys.argv) > 1 and not sys.argv[1].startswith('--')
        else '/tactip/prediction'
    )
    sys.exit(spin_node(lambda: SamplePublisher(topic)))
