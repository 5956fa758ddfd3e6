"""Test node in its own process: republishes every message it gets on TOPIC as TOPIC/echo.

usage: python echo_node.py TYPE TOPIC [TYPE TOPIC ...]   (TYPE like tactile_msgs/msg/TapEvent)
"""

import sys

from rclpy.node import Node
from tactile_common.interfaces import import_type
from tactile_common.node_support import spin_node
from tactile_common.qos import EVENT_QOS


class EchoNode(Node):
    def __init__(self, pairs):
        super().__init__('roundtrip_echo')
        self._keep = []
        for type_name, topic in pairs:
            msg_class = import_type(type_name)
            publisher = self.create_publisher(msg_class, topic + '/echo', EVENT_QOS)
            self._keep.append(
                self.create_subscription(msg_class, topic, publisher.publish, EVENT_QOS)
            )


if __name__ == '__main__':
    argv = sys.argv[1:]
    sys.exit(spin_node(lambda: EchoNode(list(zip(argv[0::2], argv[1::2], strict=True)))))
