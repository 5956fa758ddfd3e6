"""live_view_core: the graph's messages as Foxglove messages, decoded back with their schemas."""

import math

import numpy as np
import pytest
from google.protobuf.json_format import MessageToDict
from tactile_tools.foxglove_client import protobuf_class
from tactile_tools.plate_geometry import load_plate_geometry

from tactile_msgs.msg import (
    Decision,
    GaussianMixture,
    MarkerFrame,
    QuantityEstimate,
    TactilePrediction,
    TapObservation,
)
from tactile_tools import live_view_core as core


def as_dict(message) -> dict:
    """A foxglove-sdk message decoded with its own protobuf schema."""
    schema = type(message).get_schema()
    cls = protobuf_class(schema.name, schema.data)
    return MessageToDict(cls.FromString(message.encode()), preserving_proto_field_name=True)


@pytest.fixture(scope='module')
def plate():
    return load_plate_geometry()


def image(width=4, height=3, encoding='mono8', step=None, data=None):
    from sensor_msgs.msg import Image

    step = step if step is not None else width
    msg = Image(width=width, height=height, encoding=encoding, step=step)
    msg.data = bytes(range(step * height)) if data is None else data
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 34
    msg.header.frame_id = 'tactip_camera'
    return msg


def test_raw_image_keeps_pixels_geometry_and_stamp():
    decoded = as_dict(core.raw_image(image()))
    assert decoded['width'] == 4 and decoded['height'] == 3 and decoded['step'] == 4
    assert decoded['encoding'] == 'mono8' and decoded['frame_id'] == 'tactip_camera'
    assert decoded['timestamp'] == '1970-01-01T00:00:12.000000034Z'
    import base64

    assert base64.b64decode(decoded['data']) == bytes(range(12))


@pytest.mark.parametrize(
    'msg, reason',
    [
        (image(encoding='jpeg'), 'image_encoding'),
        (image(data=b'\x00' * 5), 'image_size'),
        (image(width=0), 'image_size'),
    ],
)
def test_raw_image_rejects_what_it_cannot_show(msg, reason):
    with pytest.raises(core.ViewInputError) as error:
        core.raw_image(msg)
    assert error.value.reason == reason


def marker_frame(n=127, untracked=(3, 40, 41), seed=0):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0, 480, (n, 2))
    displacement = np.zeros((n, 2))
    displacement[0] = [0.0, 0.0]  # still: coldest colour
    displacement[1] = [30.0, 40.0]  # 50 px: beyond full scale
    displacement[2:] = rng.normal(0, 2, (n - 2, 2))
    tracked = np.ones(n, bool)
    tracked[list(untracked)] = False
    return (
        MarkerFrame(
            n_markers=n,
            n_tracked=int(tracked.sum()),
            positions=positions.astype(np.float32).ravel().tolist(),
            displacement=displacement.astype(np.float32).ravel().tolist(),
            tracked=tracked.tolist(),
        ),
        positions,
        displacement,
        tracked,
    )


def test_marker_annotations_one_rest_point_and_arrow_per_tracked_marker():
    frame, positions, displacement, tracked = marker_frame()
    decoded = as_dict(core.marker_annotations(frame, full_scale_px=10.0))
    rest, shafts, now = decoded['points']
    assert rest['type'] == 'POINTS' and shafts['type'] == 'LINE_LIST' and now['type'] == 'POINTS'
    n_tracked = int(tracked.sum())
    assert len(rest['points']) == n_tracked == 124
    assert len(shafts['points']) == 2 * n_tracked and len(now['points']) == n_tracked
    expected_rest = (positions - displacement)[tracked]
    got_rest = np.array([[p.get('x', 0.0), p.get('y', 0.0)] for p in rest['points']])
    np.testing.assert_allclose(got_rest, expected_rest, atol=1e-3)
    got_now = np.array([[p.get('x', 0.0), p.get('y', 0.0)] for p in now['points']])
    np.testing.assert_allclose(got_now, positions[tracked], atol=1e-3)
    still, moved = now['outline_colors'][0], now['outline_colors'][1]
    assert still.get('b') == 1.0 and 'r' not in still  # 0 px: blue
    assert moved.get('r') == 1.0 and 'b' not in moved  # >= full scale: red
    meta = {kv['key']: kv['value'] for kv in decoded['metadata']}
    assert meta == {'n_markers': '127', 'n_tracked': '124'}


def test_marker_annotations_reject_wrong_lengths_and_nan():
    frame, *_ = marker_frame()
    frame.displacement = frame.displacement[:-2]
    with pytest.raises(core.ViewInputError, match='expected 254, 254, 127') as error:
        core.marker_annotations(frame, 10.0)
    assert error.value.reason == 'marker_length'
    frame, *_ = marker_frame()
    values = list(frame.positions)
    values[0] = float('nan')
    frame.positions = values
    with pytest.raises(core.ViewInputError) as error:
        core.marker_annotations(frame, 10.0)
    assert error.value.reason == 'marker_nan'


def estimate(name, unit, weights, means, sigmas, entropy=0.5):
    weights, means, sigmas = (np.asarray(v, float) for v in (weights, means, sigmas))
    mean = float(weights @ means)
    std = math.sqrt(float(weights @ (sigmas**2 + means**2)) - mean**2)
    mode = float(means[np.argmax(weights / sigmas)])
    return QuantityEstimate(
        name=name,
        unit=unit,
        mode=mode,
        mean=mean,
        std=std,
        entropy=entropy,
        mixture=GaussianMixture(
            weights=weights.tolist(), means=means.tolist(), sigmas=sigmas.tolist()
        ),
    )


def prediction(tap_id=7, position=0.002, orientation=0.5236, entropy=0.5):
    return TactilePrediction(
        tap_id=tap_id,
        model_id='mdn5.pt',
        estimates=[
            estimate(
                'position',
                'm',
                [0.7, 0.3],
                [position, position - 0.006],
                [0.0005, 0.001],
                entropy,
            ),
            estimate('orientation', 'rad', [1.0], [orientation], [0.02]),
            estimate('curvature', 'lroc', [0.5, 0.5], [0.3, 0.9], [0.1, 0.1]),
        ],
    )


def test_prediction_series_are_in_the_paper_units():
    out = core.prediction_channels(prediction(), density_points=400)
    assert set(out) == {
        f'/view/{kind}/{q}' for kind in ('prediction', 'density') for q in core.QUANTITIES
    }
    position = out['/view/prediction/position']
    assert position['unit'] == 'mm' and position['tap_id'] == 7
    assert position['mode'] == pytest.approx(2.0)
    assert position['mean'] == pytest.approx(0.7 * 2.0 + 0.3 * -4.0)
    assert position['mean_plus_std'] - position['mean_minus_std'] == pytest.approx(
        2 * position['std']
    )
    assert position['entropy'] == 0.5 and position['entropy_unit'] == 'nats'
    orientation = out['/view/prediction/orientation']
    assert orientation['unit'] == 'deg'
    assert orientation['mode'] == pytest.approx(math.degrees(0.5236))
    assert out['/view/prediction/curvature']['unit'] == 'LROC'


def test_density_is_the_mixture_pdf_per_display_unit():
    density = core.prediction_channels(prediction(), density_points=2000)['/view/density/position']
    x, p = np.array(density['x']), np.array(density['density'])
    assert density['unit'] == 'mm' and density['components'] == 2 and x.size == 2000
    assert np.trapezoid(p, x) == pytest.approx(1.0, abs=1e-3)  # a density in 1/mm
    assert x[np.argmax(p)] == pytest.approx(2.0, abs=0.02)  # the narrow, heavy component
    assert x.min() == pytest.approx(-4.0 - 4 * 1.0) and x.max() == pytest.approx(2.0 + 4 * 0.5)


@pytest.mark.parametrize(
    'change, reason',
    [
        (lambda e: setattr(e, 'name', 'hardness'), 'unknown_quantity'),
        (lambda e: setattr(e, 'entropy', float('nan')), 'prediction_nan'),
        (lambda e: setattr(e.mixture, 'sigmas', [0.001]), 'mixture_length'),
        (lambda e: setattr(e.mixture, 'sigmas', [0.001, 0.0]), 'mixture_invalid'),
        (lambda e: setattr(e.mixture, 'means', [0.0, float('inf')]), 'mixture_invalid'),
        (lambda e: setattr(e.mixture, 'weights', [0.0, 0.0]), 'mixture_invalid'),
    ],
)
def test_bad_predictions_are_rejected_with_a_reason(change, reason):
    msg = prediction()
    change(msg.estimates[0])
    with pytest.raises(core.ViewInputError) as error:
        core.prediction_channels(msg, 100)
    assert error.value.reason == reason


def test_decision_in_the_paper_units():
    msg = Decision(
        tap_ids=[3, 4], estimates=prediction().estimates, accepted=True, reason='entropy 0.4 < 1'
    )
    decision = core.decision_dict(msg)
    assert decision['tap_ids'] == [3, 4] and decision['taps'] == 2 and decision['accepted']
    assert decision['reason'] == 'entropy 0.4 < 1'
    assert [e['unit'] for e in decision['estimates']] == ['mm', 'deg', 'LROC']
    assert decision['estimates'][0]['mode'] == pytest.approx(2.0)


def observation(tap_id, x, y=0.0, z=0.006, yaw=0.0):
    msg = TapObservation(tap_id=tap_id)
    msg.sensor_pose.position.x, msg.sensor_pose.position.y, msg.sensor_pose.position.z = x, y, z
    msg.sensor_pose.orientation.z = math.sin(yaw / 2)
    msg.sensor_pose.orientation.w = math.cos(yaw / 2)
    return msg


def entities(scene: core.SceneModel) -> dict:
    return {e['id']: e for e in as_dict(scene.update())['entities']}


def test_scene_draws_the_plate_with_nine_ridges(plate):
    scene = entities(core.SceneModel(plate))
    plate_entity = scene['plate']
    assert plate_entity['frame_id'] == core.WORK_FRAME
    assert len(plate_entity['cubes']) == 1 + 9 and len(plate_entity['lines']) == 9
    crest_x = [line['points'][0].get('x', 0.0) for line in plate_entity['lines']]
    assert crest_x == pytest.approx([(k - 5) * 0.070 for k in range(1, 10)])
    assert plate_entity['texts'][8]['text'].startswith('9: flat')
    assert 'tip' not in scene  # no robot pose yet


def test_scene_tip_apex_is_the_robot_pose(plate):
    from geometry_msgs.msg import PoseStamped

    model = core.SceneModel(plate)
    pose = PoseStamped()
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.071, -0.002, 0.0065
    pose.pose.orientation.z, pose.pose.orientation.w = math.sin(0.2), math.cos(0.2)
    model.on_pose(pose)
    apex = entities(model)['tip']['spheres'][1]['pose']
    assert apex['position'] == pytest.approx({'x': 0.071, 'y': -0.002, 'z': 0.0065})
    assert apex['orientation'] == pytest.approx({'z': math.sin(0.2), 'w': math.cos(0.2)})
    pose.pose.position.z = float('nan')
    with pytest.raises(core.ViewInputError):
        model.on_pose(pose)


def test_scene_taps_coloured_by_entropy_and_the_crest_under_a_true_estimate(plate):
    model = core.SceneModel(plate)
    crest = plate.crest_x[5]  # stimulus 6
    for tap_id, (offset, entropy) in enumerate([(0.002, 0.1), (-0.004, 2.0), (0.001, 1.0)]):
        yaw = math.radians(20)
        model.on_tap(observation(tap_id, crest + offset, yaw=yaw))
        model.on_prediction(prediction(tap_id, position=offset, orientation=yaw, entropy=entropy))
    model.on_tap(observation(9, crest))  # no prediction yet: grey
    scene = entities(model)
    colors = [s['color'] for s in scene['taps']['spheres']]
    assert colors[0].get('g') == 1.0 and 'r' not in colors[0]  # lowest entropy: green
    assert colors[1].get('r') == 1.0 and 'g' not in colors[1]  # highest: red
    assert colors[2]['r'] == pytest.approx(0.9 / 1.9)
    assert colors[3]['r'] == colors[3]['g'] == colors[3]['b']
    (a, b) = scene['estimated_crest']['lines'][0]['points']
    assert a.get('x', 0.0) == pytest.approx(crest) and b.get('x', 0.0) == pytest.approx(crest)
    assert abs(b['y'] - a['y']) == pytest.approx(plate.ridge_length)


def test_an_accepted_decision_ends_the_episode(plate):
    model = core.SceneModel(plate)
    model.on_tap(observation(1, 0.001))
    model.on_tap(observation(2, 0.002))
    model.on_decision(Decision(tap_ids=[1, 2], estimates=prediction().estimates, accepted=True))
    assert len(entities(model)['taps']['spheres']) == 2  # shown until the next tap
    model.on_tap(observation(3, 0.003))
    assert len(entities(model)['taps']['spheres']) == 1
    assert 'estimated_crest' not in entities(model)
    model.on_tap(TapObservation(tap_id=4))  # unknown (all-zero) pose: not placed
    assert len(entities(model)['taps']['spheres']) == 1
    no_rotation = observation(5, 0.004)
    no_rotation.sensor_pose.orientation.w = 0.0
    with pytest.raises(core.ViewInputError) as error:
        model.on_tap(no_rotation)
    assert error.value.reason == 'pose_invalid'
    assert len(entities(model)['taps']['spheres']) == 1


def test_health_board_lists_every_node_once_with_its_latest_status():
    from tactile_common.node_support import status_message

    board = core.HealthBoard()
    board.update('/tracker/status', status_message('tracker', 'ok', 'old', {'fps': 1}), 10.0)
    board.update('/tracker/status', status_message('tracker', 'warn', 'slow', {'fps': 9}), 11.0)
    board.update('/bridge/status', status_message('bridge', 'error', 'down', {}), 11.5)
    nodes = core.HealthBoard.snapshot(board, 12.0)['nodes']
    assert [n['topic'] for n in nodes] == ['/bridge/status', '/tracker/status']
    assert nodes[1] == {
        'topic': '/tracker/status',
        'name': 'tracker',
        'level': 'WARN',
        'message': 'slow',
        'age_s': 1.0,
        'values': {'fps': '9'},
    }
    assert nodes[0]['level'] == 'ERROR'
    later = board.snapshot(16.1)['nodes']  # the tracker silent for 5.1 s, the bridge for 4.6 s
    assert [n['level'] for n in later] == ['ERROR', 'STALE']
    assert later[1]['message'] == 'slow' and later[1]['age_s'] == 5.1
