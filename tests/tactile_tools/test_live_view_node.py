"""live_view in this process (private rclpy context): parameters, refused settings, rejections."""

import pytest
from isolation import domain, free_port
from rclpy.parameter import Parameter

DOMAIN_ID = domain(38)


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))


def live_view(ros, **params):
    from tactile_tools.live_view import LiveViewNode

    overrides = [Parameter(k, value=v) for k, v in {'port': 0, **params}.items()]
    return ros.add(LiveViewNode(context=ros.context, parameter_overrides=overrides))


def test_every_parameter_is_read_only_and_tells_the_truth(ros):
    from param_truth import check_parameters

    node = live_view(ros)
    check_parameters(node, {})
    assert node.get_parameter('host').value == '127.0.0.1'  # loopback unless told otherwise


@pytest.mark.parametrize(
    'params, reason',
    [
        ({'entropy_quantity': 'hardness'}, 'must be one of position, orientation, curvature'),
        ({'scene_file': '/nonexistent/scene.yaml'}, 'cannot read scene file'),
    ],
)
def test_invalid_settings_are_refused_with_the_reason(ros, params, reason):
    from tactile_tools.live_view import LiveViewNode

    overrides = [Parameter(k, value=v) for k, v in {'port': 0, **params}.items()]
    with pytest.raises(ValueError, match=reason):
        LiveViewNode(context=ros.context, parameter_overrides=overrides)


def test_a_busy_port_and_an_existing_file_are_refused(ros, tmp_path):
    import socket

    from tactile_tools.live_view import LiveViewNode

    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ValueError, match=f'cannot serve on 127.0.0.1:{port}'):
            LiveViewNode(context=ros.context, parameter_overrides=[Parameter('port', value=port)])
    existing = tmp_path / 'view.mcap'
    existing.write_bytes(b'keep')
    with pytest.raises(ValueError, match='exists'):
        LiveViewNode(
            context=ros.context,
            parameter_overrides=[
                Parameter('port', value=free_port()),
                Parameter('mcap_path', value=str(existing)),
            ],
        )
    assert existing.read_bytes() == b'keep'


def test_malformed_messages_are_counted_and_never_shown(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from tactile_common.qos import SENSOR_QOS, STATUS_QOS

    from tactile_msgs.msg import MarkerFrame, QuantityEstimate, TactilePrediction

    path = tmp_path / 'view.mcap'
    live_view(ros, mcap_path=str(path))  # the file watches every channel
    probe = ros.node('live_view_node_probe')
    status = {}
    probe.create_subscription(
        DiagnosticStatus,
        '/live_view/status',
        lambda msg: status.update({kv.key: kv.value for kv in msg.values}),
        STATUS_QOS,
    )
    frames = probe.create_publisher(MarkerFrame, '/tactip/displacement', SENSOR_QOS)
    predictions = probe.create_publisher(TactilePrediction, '/tactip/prediction', SENSOR_QOS)
    ros.wait_for(lambda: frames.get_subscription_count() and predictions.get_subscription_count())

    def both_rejected():  # publish until the node's status counts both
        frames.publish(MarkerFrame(n_markers=2, positions=[1.0], displacement=[], tracked=[]))
        bad = QuantityEstimate(name='hardness', unit='N')
        predictions.publish(TactilePrediction(tap_id=1, estimates=[bad]))
        return status.get('rejected.marker_length') and status.get('rejected.unknown_quantity')

    ros.wait_for(both_rejected, timeout=15, period=0.5)
    assert int(status['rejected.marker_length']) >= 1
    assert int(status['rejected.unknown_quantity']) >= 1
    assert 'accepted.markers' not in status and 'accepted.predictions' not in status
    assert status['mcap_path'] == str(path)
