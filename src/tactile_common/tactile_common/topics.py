"""Default topic, action and service names of the graph (all remappable).

The names are relative, so they resolve in the node's namespace: in the default namespace
'tactip/image_raw' is /tactip/image_raw, and a second sensor's pipeline started with
``--ros-args -r __ns:=/left`` talks on /left/tactip/image_raw, /left/robot/tap, ... beside the
first without crosstalk. Names stored in recordings are resolved ones (``resolved``).
"""

IMAGE_RAW = 'tactip/image_raw'
DISPLACEMENT = 'tactip/displacement'
TAP_OBSERVATION = 'tactip/tap'
DEBUG_IMAGE = 'tactip/debug_image'
PREDICTION = 'tactip/prediction'
DECISION = 'tactip/decision'
SIM_MARKERS = 'tactip/sim/markers'
SIM_SENSOR_POSE = 'sim/sensor_pose'
ROBOT_TAP_ACTION = 'robot/tap'
ROBOT_TAP_EVENT = 'robot/tap_event'
ROBOT_POSE = 'robot/pose'
ROBOT_MOVE_SERVICE = 'robot/move_to'
STATUS = '~/status'


def resolved(name: str, namespace: str = '/') -> str:
    """The absolute name of a relative one in ``namespace`` (absolute names are kept)."""
    if name.startswith('/'):
        return name
    return namespace.rstrip('/') + '/' + name
