"""QoS profiles of the graph: images best-effort sensor data, events reliable."""

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

#: Camera images and per-frame marker data: drop rather than queue.
SENSOR_QOS = qos_profile_sensor_data

#: Taps, observations, predictions, decisions, robot events: every message counts, so none
#: is ever dropped for want of room. Reliable and keep-all: a writer keeps each message until
#: every reader has it, and a reader queues what its callback has not taken yet, however
#: deep the backlog (a recording replayed at full speed, a burst of 1000 taps: the
#: predictor's flood test). A reader that falls far behind slows its writer instead
#: (publish waits for room) rather than losing messages.
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=0,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def matching_qos(publishers, depth: int) -> QoSProfile:
    """A subscription QoS every publisher in ``publishers`` (TopicEndpointInfo) matches:
    reliable only if all are reliable, transient-local only if all are (and there are some).

    With no publisher known yet (a topic seen only through its subscribers, or a publisher
    whose endpoint is not discovered yet) it is best effort, which matches any publisher
    that turns up; reliable would never hear a best-effort camera."""
    reliable = bool(publishers) and all(
        p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers
    )
    latched = bool(publishers) and all(
        p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


#: Status topics: reliable, shallow.
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
