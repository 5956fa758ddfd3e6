"""ROS-free core of the live view: the graph's messages -> Foxglove messages.

Inputs are duck-typed: anything with the fields of the ROS message (sensor_msgs/Image,
tactile_msgs/MarkerFrame, TapObservation, TactilePrediction, Decision, geometry_msgs/PoseStamped,
diagnostic_msgs/DiagnosticStatus) will do, so this module imports neither rclpy nor the
generated message packages. Outputs are foxglove-sdk message objects (images, image
annotations, the 3D scene) or plain dicts for the JSON channels (time series, densities,
decisions, health) whose JSON schemas are in ``JSON_SCHEMAS``.

Numbers shown to people are in the paper's units (mm, deg, LROC); messages carry SI units.
Malformed input raises ``ViewInputError`` with a reason the node counts; nothing is half-updated.
"""

from __future__ import annotations

import json
import math
import os
from collections import OrderedDict
from dataclasses import dataclass

import foxglove
import numpy as np
from foxglove.channels import ImageAnnotationsChannel, RawImageChannel, SceneUpdateChannel
from foxglove.messages import (
    Color,
    CubePrimitive,
    ImageAnnotations,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point2,
    Point3,
    PointsAnnotation,
    PointsAnnotationType,
    Pose,
    Quaternion,
    RawImage,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from mdn_perception.mixture import Mixture
from tactile_common.conversions import yaw_of
from tactile_common.decision_outcome import OUTCOME_NAMES, outcome_name

WORK_FRAME = 'work'

#: Foxglove channels of the live view: topic -> schema name. Images keep the graph's topic
#: names, so the Image panels also show the graph's own recordings (sensor_msgs/Image).
QUANTITIES = ('position', 'orientation', 'curvature')
CHANNELS = {
    '/tactip/image_raw': 'foxglove.RawImage',
    '/tactip/debug_image': 'foxglove.RawImage',
    '/view/markers': 'foxglove.ImageAnnotations',
    **{f'/view/prediction/{q}': 'tactile_tools.PredictionSeries' for q in QUANTITIES},
    **{f'/view/density/{q}': 'tactile_tools.MixtureDensity' for q in QUANTITIES},
    '/view/decision': 'tactile_tools.Decision',
    '/view/scene': 'foxglove.SceneUpdate',
    '/view/health': 'tactile_tools.Health',
}

#: (unit shown, factor from the message's SI unit) per quantity.
DISPLAY_UNITS = {
    'position': ('mm', 1e3),
    'orientation': ('deg', 180.0 / math.pi),
    'curvature': ('LROC', 1.0),
}

#: Image encodings the Foxglove Image panel decodes as RawImage.
RAW_ENCODINGS = {
    'mono8',
    '8UC1',
    'mono16',
    '16UC1',
    'rgb8',
    'bgr8',
    '8UC3',
    'rgba8',
    'bgra8',
    'yuv422',
    'uyvy',
    'yuyv',
    '32FC1',
}

_NUMBER = {'type': 'number'}
_ESTIMATE = {
    'type': 'object',
    'properties': {
        'quantity': {'type': 'string'},
        'unit': {'type': 'string'},
        'mode': _NUMBER,
        'mean': _NUMBER,
        'std': _NUMBER,
        'entropy': _NUMBER,
    },
}
_DECISION_ESTIMATE = {
    'type': 'object',
    'properties': {
        **_ESTIMATE['properties'],
        'mixture': {
            'type': 'object',
            'properties': {
                k: {'type': 'array', 'items': _NUMBER} for k in ('weights', 'means', 'sigmas')
            },
        },
    },
}
JSON_SCHEMAS = {
    'tactile_tools.PredictionSeries': {
        'title': 'One quantity of one tap prediction, in the paper units',
        'type': 'object',
        'properties': {
            **_ESTIMATE['properties'],
            'tap_id': {'type': 'integer'},
            'model_id': {'type': 'string'},
            'mean_minus_std': _NUMBER,
            'mean_plus_std': _NUMBER,
            'entropy_unit': {'type': 'string'},
        },
    },
    'tactile_tools.MixtureDensity': {
        'title': "The latest prediction's mixture density p(y) sampled on a grid",
        'type': 'object',
        'properties': {
            'tap_id': {'type': 'integer'},
            'quantity': {'type': 'string'},
            'unit': {'type': 'string'},
            'x': {'type': 'array', 'items': _NUMBER},
            'density': {'type': 'array', 'items': _NUMBER},
            'components': {'type': 'integer'},
        },
    },
    'tactile_tools.Decision': {
        'title': 'A decision of the sequential-decision node, in the paper units',
        'type': 'object',
        'properties': {
            'tap_ids': {'type': 'array', 'items': {'type': 'integer'}},
            'taps': {'type': 'integer'},
            'accepted': {'type': 'boolean'},
            'outcome': {'type': 'string', 'enum': list(OUTCOME_NAMES)},
            'reason': {'type': 'string'},
            'estimates': {'type': 'array', 'items': _DECISION_ESTIMATE},
        },
    },
    'tactile_tools.Health': {
        'title': "Every node's latest ~/status",
        'type': 'object',
        'properties': {
            'nodes': {
                'type': 'array',
                'items': {
                    'type': 'object',
                    'properties': {
                        'topic': {'type': 'string'},
                        'name': {'type': 'string'},
                        'level': {'type': 'string'},
                        'message': {'type': 'string'},
                        'age_s': _NUMBER,
                        'values': {'type': 'object', 'additionalProperties': {'type': 'string'}},
                    },
                },
            },
        },
    },
}

_TYPED_CHANNELS = {
    'foxglove.RawImage': RawImageChannel,
    'foxglove.ImageAnnotations': ImageAnnotationsChannel,
    'foxglove.SceneUpdate': SceneUpdateChannel,
}


def make_channels(context) -> dict:
    """One Foxglove channel per entry of ``CHANNELS``, on ``context`` (its server, MCAP file)."""
    channels = {}
    for topic, schema_name in CHANNELS.items():
        if schema_name in _TYPED_CHANNELS:
            channels[topic] = _TYPED_CHANNELS[schema_name](topic, context=context)
        else:
            schema = foxglove.Schema(
                name=schema_name,
                encoding='jsonschema',
                data=json.dumps(JSON_SCHEMAS[schema_name]).encode(),
            )
            channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding='json', context=context
            )
    return channels


def open_mcap_file(path: str, context):
    """An MCAP writer of ``context``'s channels into ``path``.partial; ValueError if path exists.

    ``finish_mcap_file`` completes it, so an interrupted run never leaves a half-written file
    under the final name.
    """
    if os.path.exists(path):
        raise ValueError(f'{path} exists; choose a new file')
    try:
        return foxglove.open_mcap(path + '.partial', allow_overwrite=True, context=context)
    except Exception as error:  # the SDK's own error types: unwritable folder, full disk
        raise ValueError(f'cannot write {path}.partial: {error}') from error


def finish_mcap_file(writer, path: str) -> None:
    """Write the MCAP footer, fsync, rename FILE.partial to FILE and fsync the folder."""
    writer.close()
    partial = path + '.partial'
    with open(partial, 'rb') as handle:
        os.fsync(handle.fileno())
    os.replace(partial, path)
    folder = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


_LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
_REST_COLOR = Color(r=0.7, g=0.7, b=0.7, a=0.9)
_GREY = Color(r=0.6, g=0.6, b=0.6, a=1.0)


class ViewInputError(ValueError):
    """A message the view cannot show; ``reason`` is the counter key, the text says why."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


@dataclass(frozen=True)
class PlateGeometry:
    """What the scene draws of the stimulus plate, in metres (work frame, z up).

    Stimulus k (1..n) is a block centred on its crest line x = crest_x[k-1], running along y.
    """

    crest_x: tuple
    radii: tuple
    lroc: tuple
    half_width: float
    ridge_length: float
    plate_top_z: float
    crest_z: float
    tip_radius: float


def _timestamp(header) -> Timestamp:
    return Timestamp(sec=int(header.stamp.sec), nsec=int(header.stamp.nanosec))


def magnitude_color(fraction: float) -> Color:
    """Blue (0) through green to red (1) for a value scaled to [0, 1]."""
    f = min(1.0, max(0.0, fraction))
    return Color(r=f, g=1.0 - abs(2.0 * f - 1.0), b=1.0 - f, a=1.0)


def _finite(values, reason: str, what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ViewInputError(reason, f'{what} holds NaN or infinite values')
    return array


def raw_image(msg) -> RawImage:
    """A sensor_msgs/Image as a Foxglove RawImage (the bytes are copied once, not converted)."""
    if msg.encoding not in RAW_ENCODINGS:
        raise ViewInputError('image_encoding', f'image encoding {msg.encoding!r} is not shown')
    height, step = int(msg.height), int(msg.step)
    data = bytes(msg.data)
    if height <= 0 or int(msg.width) <= 0 or step <= 0 or len(data) < step * height:
        raise ViewInputError(
            'image_size',
            f'image {msg.width}x{height} step {step} with {len(data)} B of data is malformed',
        )
    return RawImage(
        timestamp=_timestamp(msg.header),
        frame_id=msg.header.frame_id,
        width=int(msg.width),
        height=height,
        encoding=msg.encoding,
        step=step,
        data=data,
    )


def marker_annotations(frame, full_scale_px: float) -> ImageAnnotations:
    """A MarkerFrame as image annotations over the raw image.

    Three annotations, each over the tracked markers only: their rest (no-contact) positions
    as grey points, an arrow shaft from rest to current position, and the current positions,
    both coloured by displacement magnitude (blue 0 px, red ``full_scale_px`` or more).
    """
    n = int(frame.n_markers)
    positions = np.asarray(frame.positions, dtype=float)
    displacement = np.asarray(frame.displacement, dtype=float)
    tracked = np.asarray(frame.tracked, dtype=bool)
    if positions.size != 2 * n or displacement.size != 2 * n or tracked.size != n:
        raise ViewInputError(
            'marker_length',
            f'marker frame with n_markers {n} has {positions.size} positions, '
            f'{displacement.size} displacements and {tracked.size} tracked flags '
            f'(expected {2 * n}, {2 * n}, {n})',
        )
    positions = positions.reshape(n, 2)[tracked]
    displacement = displacement.reshape(n, 2)[tracked]
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(displacement))):
        raise ViewInputError('marker_nan', 'marker frame holds NaN or infinite positions')
    rest = positions - displacement
    colors = [magnitude_color(m / full_scale_px) for m in np.hypot(*displacement.T)]
    stamp = _timestamp(frame.header)
    rest_points = [Point2(x=float(x), y=float(y)) for x, y in rest]
    now_points = [Point2(x=float(x), y=float(y)) for x, y in positions]
    shafts = [p for pair in zip(rest_points, now_points, strict=True) for p in pair]
    return ImageAnnotations(
        points=[
            PointsAnnotation(
                timestamp=stamp,
                type=PointsAnnotationType.Points,
                points=rest_points,
                outline_color=_REST_COLOR,
                fill_color=_REST_COLOR,
                thickness=3.0,
            ),
            PointsAnnotation(
                timestamp=stamp,
                type=PointsAnnotationType.LineList,
                points=shafts,
                outline_colors=[c for c in colors for _ in (0, 1)],
                thickness=2.0,
            ),
            PointsAnnotation(
                timestamp=stamp,
                type=PointsAnnotationType.Points,
                points=now_points,
                outline_colors=colors,
                thickness=5.0,
            ),
        ],
        metadata=[
            KeyValuePair(key='n_markers', value=str(n)),
            KeyValuePair(key='n_tracked', value=str(len(rest_points))),
        ],
    )


def estimate_in_display_units(estimate) -> dict:
    """A QuantityEstimate's summaries in the paper's units (entropy unchanged, nats)."""
    if estimate.name not in DISPLAY_UNITS:
        raise ViewInputError(
            'unknown_quantity',
            f'quantity {estimate.name!r} is not one of {", ".join(DISPLAY_UNITS)}',
        )
    unit, scale = DISPLAY_UNITS[estimate.name]
    values = _finite(
        [estimate.mode, estimate.mean, estimate.std, estimate.entropy],
        'prediction_nan',
        f'{estimate.name} estimate',
    )
    mode, mean, std = values[:3] * scale
    return {
        'quantity': estimate.name,
        'unit': unit,
        'mode': float(mode),
        'mean': float(mean),
        'std': float(abs(std)),
        'entropy': float(values[3]),
    }


def display_mixture(estimate) -> Mixture:
    """The estimate's Gaussian mixture in the paper's units (ViewInputError if malformed)."""
    _, scale = DISPLAY_UNITS[estimate.name]
    mixture = estimate.mixture
    weights, means, sigmas = (
        np.asarray(values, dtype=float)
        for values in (mixture.weights, mixture.means, mixture.sigmas)
    )
    if not weights.size == means.size == sigmas.size or weights.size == 0:
        raise ViewInputError(
            'mixture_length',
            f'{estimate.name} mixture has {weights.size} weights, {means.size} means and '
            f'{sigmas.size} sigmas',
        )
    try:
        return Mixture(weights, means * scale, sigmas * scale)
    except ValueError as error:
        raise ViewInputError('mixture_invalid', f'{estimate.name} mixture: {error}') from error


def mixture_density(estimate, points: int) -> dict:
    """The estimate's Gaussian mixture sampled on ``points`` values, in the paper's units.

    The grid spans every component's mean +- 4 sigma; the density is per display unit.
    """
    shown = display_mixture(estimate)
    low = (shown.means - 4 * shown.sigmas).min()
    high = (shown.means + 4 * shown.sigmas).max()
    grid = np.linspace(low, high, points)
    return {
        'quantity': estimate.name,
        'unit': DISPLAY_UNITS[estimate.name][0],
        'x': grid.tolist(),
        'density': shown.pdf(grid)[0].tolist(),
        'components': shown.n_components,
    }


def prediction_channels(msg, density_points: int) -> dict:
    """A TactilePrediction as {topic: JSON dict}: one series and one density per quantity."""
    out = {}
    for estimate in msg.estimates:
        summary = estimate_in_display_units(estimate)
        density = mixture_density(estimate, density_points)
        out[f'/view/prediction/{estimate.name}'] = {
            'tap_id': int(msg.tap_id),
            'model_id': msg.model_id,
            **summary,
            'mean_minus_std': summary['mean'] - summary['std'],
            'mean_plus_std': summary['mean'] + summary['std'],
            'entropy_unit': 'nats',
        }
        out[f'/view/density/{estimate.name}'] = {'tap_id': int(msg.tap_id), **density}
    return out


def decision_outcome(msg) -> str:
    """'localised', 'flat' or 'gave_up'; ViewInputError for an unknown code."""
    try:
        return outcome_name(msg)
    except ValueError as error:
        raise ViewInputError('unknown_outcome', str(error)) from error


def decision_estimate(estimate) -> dict:
    """A decision's estimate in the paper's units, with every component of its posterior."""
    mixture = display_mixture(estimate)
    return {
        **estimate_in_display_units(estimate),
        'mixture': {
            'weights': mixture.weights[0].tolist(),
            'means': mixture.means[0].tolist(),
            'sigmas': mixture.sigmas[0].tolist(),
        },
    }


def decision_dict(msg) -> dict:
    """A Decision in the paper's units: 'flat' says nothing to localise (no position)."""
    return {
        'tap_ids': [int(t) for t in msg.tap_ids],
        'taps': len(msg.tap_ids),
        'accepted': bool(msg.accepted),
        'outcome': decision_outcome(msg),
        'reason': msg.reason,
        'estimates': [decision_estimate(e) for e in msg.estimates],
    }


class HealthBoard:
    """The latest ~/status of every node, by topic; a node silent for ``stale_after_s`` is STALE.

    Nodes publish their status about once a second, so a silent one has stopped or hangs.
    """

    def __init__(self, stale_after_s: float = 5.0):
        self.stale_after_s = stale_after_s
        self._latest: dict[str, tuple[float, object]] = {}

    def update(self, topic: str, status, now_s: float) -> None:
        self._latest[topic] = (now_s, status)

    def snapshot(self, now_s: float) -> dict:
        nodes = []
        for topic, (received, status) in sorted(self._latest.items()):
            age = now_s - received
            level = _LEVELS.get(_level(status.level), str(status.level))
            nodes.append(
                {
                    'topic': topic,
                    'name': status.name,
                    'level': 'STALE' if age > self.stale_after_s else level,
                    'message': status.message,
                    'age_s': round(age, 2),
                    'values': {kv.key: kv.value for kv in status.values},
                }
            )
        return {'nodes': nodes}


def _level(level) -> int:
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


@dataclass
class _Tap:
    x: float
    y: float
    z: float
    yaw: float
    entropy: float | None = None


class SceneModel:
    """The 3D scene: the plate and its ridges, the tip at the robot's pose, the episode's taps
    coloured by entropy (green lowest to red highest of the episode, grey before its
    prediction), and the crest line the latest estimate puts under the sensor.

    An episode ends with an accepted decision: the next tap starts a new one.
    """

    def __init__(self, plate: PlateGeometry, entropy_quantity='position', max_taps=100):
        self.plate = plate
        self.entropy_quantity = entropy_quantity
        self.max_taps = max_taps
        self.taps: OrderedDict[int, _Tap] = OrderedDict()
        self.pose = None
        self.crest = None  # ((x0, y0), (x1, y1)) in the work frame
        self._episode_done = False

    # --- inputs -------------------------------------------------------------------------

    def on_pose(self, pose_stamped) -> None:
        pose = pose_stamped.pose
        _finite(
            [pose.position.x, pose.position.y, pose.position.z, pose.orientation.w],
            'pose_nan',
            'robot pose',
        )
        self.pose = pose

    def on_tap(self, observation) -> None:
        """Place a tap where the sensor was (an all-zero position means unknown: not placed)."""
        p = observation.sensor_pose.position
        if p.x == 0.0 and p.y == 0.0 and p.z == 0.0:
            return
        if self._episode_done:
            self.taps.clear()
            self.crest = None
            self._episode_done = False
        try:
            yaw = yaw_of(observation.sensor_pose.orientation)
        except ValueError as error:
            raise ViewInputError('pose_invalid', f'tap {observation.tap_id}: {error}') from error
        tap = _Tap(p.x, p.y, p.z, yaw)
        self.taps[int(observation.tap_id)] = tap
        while len(self.taps) > self.max_taps:
            self.taps.popitem(last=False)

    def on_prediction(self, msg) -> None:
        estimates = {e.name: e for e in msg.estimates}
        tap = self.taps.get(int(msg.tap_id))
        if tap is not None and self.entropy_quantity in estimates:
            tap.entropy = float(estimates[self.entropy_quantity].entropy)
        self._place_crest(int(msg.tap_id), estimates)

    def on_decision(self, msg) -> None:
        if decision_outcome(msg) == 'flat':
            self.crest = None  # nothing to localise: no crest under the sensor
        elif msg.tap_ids:
            self._place_crest(int(msg.tap_ids[-1]), {e.name: e for e in msg.estimates})
        self._episode_done = bool(msg.accepted)

    def _place_crest(self, tap_id: int, estimates: dict) -> None:
        """Crest line from a tap's pose and the estimated position/orientation.

        The sensor at yaw theta perceives the ridge at orientation o and sits ``position``
        across it, so the ridge runs at theta - o from the work y axis, through the sensor's
        point moved back by ``position`` along the across-ridge direction.
        """
        tap = self.taps.get(tap_id)
        if tap is None or 'position' not in estimates:
            return
        position = float(estimates['position'].mode)
        orientation = float(estimates['orientation'].mode) if 'orientation' in estimates else 0.0
        if not (math.isfinite(position) and math.isfinite(orientation)):
            return
        phi = tap.yaw - orientation
        across = np.array([math.cos(phi), math.sin(phi)])
        along = np.array([-math.sin(phi), math.cos(phi)])
        centre = np.array([tap.x, tap.y]) - position * across
        half = self.plate.ridge_length / 2
        self.crest = (tuple(centre - half * along), tuple(centre + half * along))

    # --- output -------------------------------------------------------------------------

    def update(self) -> SceneUpdate:
        entities = [self._plate_entity(), self._taps_entity()]
        if self.pose is not None:
            entities.append(self._tip_entity())
        if self.crest is not None:
            entities.append(self._crest_entity())
        return SceneUpdate(entities=entities)

    @staticmethod
    def _entity(name, **primitives) -> SceneEntity:
        return SceneEntity(frame_id=WORK_FRAME, id=name, **primitives)

    def _plate_entity(self) -> SceneEntity:
        g = self.plate
        height = g.crest_z - g.plate_top_z
        span = max(g.crest_x) - min(g.crest_x) + 2 * g.half_width + 0.02
        centre_x = (max(g.crest_x) + min(g.crest_x)) / 2
        cubes = [
            CubePrimitive(
                pose=_pose(centre_x, 0.0, g.plate_top_z - 0.0025),
                size=Vector3(x=span, y=g.ridge_length + 0.02, z=0.005),
                color=Color(r=0.35, g=0.35, b=0.4, a=1.0),
            )
        ]
        lines, texts = [], []
        for k, (x, radius, lroc) in enumerate(
            zip(g.crest_x, g.radii, g.lroc, strict=True), start=1
        ):
            cubes.append(
                CubePrimitive(
                    pose=_pose(x, 0.0, g.plate_top_z + height / 2),
                    size=Vector3(x=2 * g.half_width, y=g.ridge_length, z=height),
                    color=Color(r=0.8, g=0.75, b=0.6, a=0.35),
                )
            )
            lines.append(
                LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip,
                    thickness=2.0,
                    scale_invariant=True,
                    points=[
                        Point3(x=x, y=-g.ridge_length / 2, z=g.crest_z),
                        Point3(x=x, y=g.ridge_length / 2, z=g.crest_z),
                    ],
                    color=Color(r=0.9, g=0.9, b=0.9, a=1.0),
                )
            )
            shape = 'flat' if radius == 0 else f'r {radius * 1e3:g} mm'
            texts.append(
                TextPrimitive(
                    pose=_pose(x, -g.ridge_length / 2 - 0.015, g.crest_z),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=Color(r=1.0, g=1.0, b=1.0, a=1.0),
                    text=f'{k}: {shape}, LROC {lroc:.2f}',
                )
            )
        return self._entity('plate', cubes=cubes, lines=lines, texts=texts)

    def _tip_entity(self) -> SceneEntity:
        """The tip: a hemisphere-sized sphere above its apex, and the apex at the exact pose."""
        p, q = self.pose.position, self.pose.orientation
        r = self.plate.tip_radius
        orientation = Quaternion(x=q.x, y=q.y, z=q.z, w=q.w)
        return self._entity(
            'tip',
            spheres=[
                SpherePrimitive(
                    pose=Pose(position=Vector3(x=p.x, y=p.y, z=p.z + r), orientation=orientation),
                    size=Vector3(x=2 * r, y=2 * r, z=2 * r),
                    color=Color(r=0.2, g=0.6, b=1.0, a=0.4),
                ),
                SpherePrimitive(
                    pose=Pose(position=Vector3(x=p.x, y=p.y, z=p.z), orientation=orientation),
                    size=Vector3(x=0.003, y=0.003, z=0.003),
                    color=Color(r=1.0, g=1.0, b=0.0, a=1.0),
                ),
            ],
        )

    def _taps_entity(self) -> SceneEntity:
        known = [t.entropy for t in self.taps.values() if t.entropy is not None]
        low, high = (min(known), max(known)) if known else (0.0, 0.0)
        spheres = []
        for tap in self.taps.values():
            if tap.entropy is None:
                color = _GREY
            else:
                fraction = (tap.entropy - low) / (high - low) if high > low else 0.0
                color = Color(r=fraction, g=1.0 - fraction, b=0.0, a=1.0)
            spheres.append(
                SpherePrimitive(
                    pose=_pose(tap.x, tap.y, tap.z),
                    size=Vector3(x=0.004, y=0.004, z=0.004),
                    color=color,
                )
            )
        return self._entity('taps', spheres=spheres)

    def _crest_entity(self) -> SceneEntity:
        (x0, y0), (x1, y1) = self.crest
        z = self.plate.crest_z + 0.001
        return self._entity(
            'estimated_crest',
            lines=[
                LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip,
                    thickness=4.0,
                    scale_invariant=True,
                    points=[Point3(x=x0, y=y0, z=z), Point3(x=x1, y=y1, z=z)],
                    color=Color(r=1.0, g=0.2, b=0.8, a=1.0),
                )
            ],
        )


def _pose(x: float, y: float, z: float) -> Pose:
    return Pose(
        position=Vector3(x=float(x), y=float(y), z=float(z)),
        orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
    )


class LiveView:
    """The whole view: each input message -> the (channel topic, payload) pairs to log.

    Shared by the live_view node and by ``view_recording``, so a recording converted later
    shows exactly what the live view showed. Raises ViewInputError for what it cannot show.
    """

    def __init__(
        self,
        plate: PlateGeometry,
        full_scale_px: float = 10.0,
        density_points: int = 200,
        entropy_quantity: str = 'position',
    ):
        self.full_scale_px = full_scale_px
        self.density_points = density_points
        self.scene_model = SceneModel(plate, entropy_quantity)
        self.board = HealthBoard()

    def image(self, channel: str, msg) -> list:
        return [(channel, raw_image(msg))]

    def markers(self, msg) -> list:
        return [('/view/markers', marker_annotations(msg, self.full_scale_px))]

    def prediction(self, msg) -> list:
        out = list(prediction_channels(msg, self.density_points).items())
        self.scene_model.on_prediction(msg)
        return out

    def decision(self, msg) -> list:
        out = [('/view/decision', decision_dict(msg))]
        self.scene_model.on_decision(msg)
        return out

    def tap(self, msg) -> list:
        self.scene_model.on_tap(msg)
        return []

    def pose(self, msg) -> list:
        self.scene_model.on_pose(msg)
        return []

    def status(self, topic: str, msg, now_s: float) -> list:
        self.board.update(topic, msg, now_s)
        return []

    def scene(self) -> list:
        return [('/view/scene', self.scene_model.update())]

    def health(self, now_s: float) -> list:
        return [('/view/health', self.board.snapshot(now_s))]
