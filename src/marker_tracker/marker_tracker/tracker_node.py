"""ROS 2 node: camera frames -> per-frame marker displacements and per-tap observations.

Subscribes: /tactip/image_raw (sensor_msgs/Image, sensor-data QoS),
/robot/tap_event (tactile_msgs/TapEvent), /robot/pose (geometry_msgs/PoseStamped).
Publishes: /tactip/displacement (tactile_msgs/MarkerFrame, every frame),
/tactip/tap (tactile_msgs/TapObservation), /tactip/debug_image (bgr8),
~/status (diagnostic_msgs/DiagnosticStatus, about once a second).
Service: ~/reset_reference (std_srvs/Trigger): rebuild the reference from the next
frames (the sensor must be out of contact).
A frame that comes more than ``max_gap_s`` after the previous one (dropped frames,
a replay with gaps) is matched straight to the reference (``correspondence``)
instead of frame to frame.
The logic lives in the ROS-free modules detection, ordering, tracking,
correspondence and taps.
"""

from __future__ import annotations

import time
from collections import deque

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Pose, PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger
from tactile_common.conversions import float32_array, stamp_to_s
from tactile_common.health import HealthCounters
from tactile_common.image_conversion import (
    ImageConversionError,
    image_to_numpy,
    numpy_to_image,
    to_mono8,
)
from tactile_common.node_support import declare, spin_node, status_message
from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS
from tactile_common.sim_time import rig_now

from tactile_common import topics
from tactile_msgs.msg import MarkerFrame, TapEvent, TapObservation

from .annotate import annotate
from .correspondence import ReferenceMatcher
from .detection import DetectionError, DetectorConfig, MarkerDetector, load_detector_config
from .taps import TapAggregator, TapFailure
from .tracking import MarkerTracker

_DETECTOR_DOC = {
    'blur_sigma': 'Gaussian pre-blur sigma, px (0 = none)',
    'block_size': 'local-mean (lighting baseline) window, odd px, > 2 marker diameters',
    'threshold': 'gray levels above the local mean that make a pixel part of a marker',
    'min_area': 'smallest marker blob, px',
    'max_area': 'largest marker blob, px',
    'min_fill': 'minimum blob compactness (1 = filled ellipse); rejects glare arcs',
    'max_aspect': 'maximum blob elongation (long/short axis)',
    'mask_radius': 'circular mask radius as a fraction of half the shorter ROI side (0 = no mask)',
    'invert': 'true for dark markers on a bright background',
    'downscale': 'detect on 2x2-averaged pixels (2, ~3x faster) or at full resolution (1, for '
    'markers under ~5 px across)',
}
_TRACKER_PARAMS = ('n_markers', 'reference_frames', 'max_jump', 'start_angle_deg')
_TAP_PARAMS = ('tap_frames', 'tap_timeout_s', 'tap_window_s', 'min_tracked_fraction')


class TrackerNode(Node):
    """Thin ROS wrapper around MarkerDetector, MarkerTracker and TapAggregator."""

    def __init__(self, **kwargs):
        super().__init__('marker_tracker', **kwargs)
        detector_file = declare(
            self,
            'detector_file',
            '',
            'detector configuration YAML (from `detect REFERENCE.png --suggest`); its values '
            'are the detector parameters\' defaults, -p overrides still win; \'\' = none',
            read_only=True,
        )
        defaults = load_detector_config(detector_file) if detector_file else DetectorConfig()

        def live(name, default, description):
            """Declare a parameter that takes effect when set (validated by _on_set_parameters)."""
            return declare(
                self,
                name,
                default,
                description,
                on_change=lambda value: self._apply_parameter(name, value),
            )

        self._values = {
            'n_markers': live(
                'n_markers',
                127,
                'markers in the reference set (127 for this TacTip, 331 for others); '
                'changing it rebuilds the reference',
            ),
            'reference_frames': live(
                'reference_frames',
                5,
                'no-contact frames averaged into the reference positions',
            ),
            'max_jump': live(
                'max_jump',
                0.5,
                'largest frame-to-frame marker move that still keeps its identity, '
                'in reference marker spacings',
            ),
            'start_angle_deg': live(
                'start_angle_deg',
                0.0,
                'canonical order: rings start at the ring-1 direction nearest this '
                'image angle, deg (0 = image +x, 90 = image up; rings run counter-clockwise on '
                'screen)',
            ),
            'tap_frames': live('tap_frames', 5, 'frames averaged per tap after AT_DEPTH'),
            'tap_timeout_s': live(
                'tap_timeout_s',
                2.0,
                'seconds after AT_DEPTH within which tap_frames must arrive; '
                'else no observation and a timeout is reported',
            ),
            'tap_window_s': live(
                'tap_window_s',
                0.25,
                'only frames captured within this many seconds after the AT_DEPTH stamp '
                'count (the robot\'s dwell at depth; 0 = no limit); keep it <= the '
                'bridge\'s dwell',
            ),
            'min_tracked_fraction': live(
                'min_tracked_fraction',
                0.8,
                'frames with fewer tracked markers than this fraction are not averaged into taps',
            ),
            'expected_width': live(
                'expected_width', 0, 'reject frames of another width, px (0 = any)'
            ),
            'expected_height': live(
                'expected_height', 0, 'reject frames of another height, px (0 = any)'
            ),
            'debug_every_n': live(
                'debug_every_n',
                3,
                'publish the annotated debug image every n-th frame (0 = never)',
            ),
            'debug_full_scale_px': live(
                'debug_full_scale_px',
                10.0,
                'displacement shown in the hottest debug colour, px',
            ),
            'crop': live(
                'crop',
                list(defaults.crop) if defaults.crop else [0, 0, 0, 0],
                'region of interest [x, y, width, height], px; all zero = whole frame',
            ),
            'mask_center': live(
                'mask_center',
                [float(v) for v in defaults.mask_center] if defaults.mask_center else [-1.0, -1.0],
                'circular mask centre [x, y] in ROI px; negative = ROI centre',
            ),
            'max_gap_s': live(
                'max_gap_s',
                0.5,
                'a frame captured more than this many seconds after the previous one is matched '
                'straight to the reference (whole-skin shift up to 2 spacings, rotation up to '
                '15 deg) instead of frame to frame; 0 = never',
            ),
        }
        for name, doc in _DETECTOR_DOC.items():
            self._values[name] = live(name, getattr(defaults, name), doc)
        self._status_period = declare(
            self, 'status_period_s', 1.0, 'seconds between ~/status messages', read_only=True
        )
        if self._status_period <= 0:
            raise ValueError(f'status_period_s must be > 0, got {self._status_period}')
        threads = declare(
            self,
            'opencv_threads',
            1,
            'OpenCV worker threads for this process (0 = OpenCV default). One core does '
            '300+ frames/s; more threads only add hand-off latency on a busy machine',
            read_only=True,
        )
        if threads < 0:
            raise ValueError(f'opencv_threads must be >= 0, got {threads}')
        cv2.setNumThreads(threads if threads > 0 else -1)
        self._detector, self._tracker, self._taps = self._build(self._values)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._health = HealthCounters()
        self._latency = deque(maxlen=300)
        self._frames_since_status = 0
        self._last_status = time.monotonic()
        self._frame_count = 0
        self._frame_shape = None
        self._last_result = None
        self._pose = None
        self._taps_emitted = 0
        self._taps_filled = 0
        self._tap_failures = {}
        self._last_stamp = None
        self._matcher = None
        self._relocated = 0

        self._pub_frame = self.create_publisher(MarkerFrame, topics.DISPLACEMENT, SENSOR_QOS)
        self._pub_tap = self.create_publisher(TapObservation, topics.TAP_OBSERVATION, EVENT_QOS)
        self._pub_debug = self.create_publisher(Image, topics.DEBUG_IMAGE, SENSOR_QOS)
        self._pub_status = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.create_subscription(Image, topics.IMAGE_RAW, self._on_image, SENSOR_QOS)
        self.create_subscription(TapEvent, topics.ROBOT_TAP_EVENT, self._on_tap_event, EVENT_QOS)
        self.create_subscription(PoseStamped, topics.ROBOT_POSE, self._on_pose, EVENT_QOS)
        self.create_service(Trigger, '~/reset_reference', self._on_reset)
        self.create_timer(0.1, self._on_timer)

    # --- parameters -------------------------------------------------------------------------

    def _build(self, values: dict):
        """Detector, tracker and tap aggregator for ``values``; ValueError when any is invalid."""
        crop = [int(v) for v in values['crop']]
        if len(crop) != 4:
            raise ValueError(f'crop must have 4 entries [x, y, width, height], got {crop}')
        centre = [float(v) for v in values['mask_center']]
        if len(centre) != 2:
            raise ValueError(f'mask_center must have 2 entries [x, y], got {centre}')
        config = DetectorConfig(
            **{name: values[name] for name in _DETECTOR_DOC},
            crop=None if not any(crop) else tuple(crop),
            mask_center=None if min(centre) < 0 else tuple(centre),
        ).validated()
        if values['max_gap_s'] < 0:
            raise ValueError(f'max_gap_s must be >= 0, got {values["max_gap_s"]}')
        for name in ('expected_width', 'expected_height', 'debug_every_n'):
            if values[name] < 0:
                raise ValueError(f'{name} must be >= 0, got {values[name]}')
        if values['debug_full_scale_px'] <= 0:
            raise ValueError(
                f'debug_full_scale_px must be > 0, got {values["debug_full_scale_px"]}'
            )
        if not (0.0 <= values['min_tracked_fraction'] <= 1.0):
            raise ValueError(
                f'min_tracked_fraction must be in [0, 1], got {values["min_tracked_fraction"]}'
            )
        tracker = MarkerTracker(
            values['n_markers'],
            values['reference_frames'],
            values['max_jump'],
            values['start_angle_deg'],
        )
        taps = TapAggregator(
            values['tap_frames'],
            values['tap_timeout_s'],
            min_tracked=int(np.ceil(values['min_tracked_fraction'] * values['n_markers'])),
            window_s=values['tap_window_s'],
        )
        return MarkerDetector(config), tracker, taps

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Refuse a set whose values together would not build a detector, tracker and taps."""
        changes = {p.name: p.value for p in params if p.name in self._values}
        try:
            self._build({**self._values, **changes})
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameter(self, name: str, value) -> None:
        """Put a set parameter into force (after _on_set_parameters accepted the whole set)."""
        self._values[name] = value
        try:
            detector, tracker, taps = self._build(self._values)
        except ValueError:
            # Part of an atomic set: the set as a whole was valid, a later value completes it.
            return
        self._detector = detector
        if name in _TRACKER_PARAMS:
            self._tracker = tracker
            self._frame_shape = None
            self._report_failure(self._taps.cancel())
            self._taps = taps
            self.get_logger().info(
                f'tracker parameter {name} changed: rebuilding the reference from the next frames'
            )
        elif name in _TAP_PARAMS:
            self._report_failure(self._taps.cancel())
            self._taps = taps

    # --- callbacks --------------------------------------------------------------------------

    def _reject(self, reason: str, detail: str) -> None:
        if self._health.reject(reason):
            self.get_logger().warning(
                f'frame rejected ({reason}): {detail} '
                f'[{self._health.rejected[reason]} so far; repeats silenced for '
                f'{self._health.warn_period_s:g} s]'
            )

    def _on_image(self, msg: Image) -> None:
        start = time.perf_counter()
        try:
            gray = to_mono8(image_to_numpy(msg), msg.encoding)
        except ImageConversionError as error:
            text = str(error)
            reason = (
                'wrong_encoding'
                if text.startswith('unsupported encoding')
                else 'empty'
                if text.startswith('empty')
                else 'corrupt'
            )
            self._reject(reason, text)
            return
        width, height = self._values['expected_width'], self._values['expected_height']
        if (width and gray.shape[1] != width) or (height and gray.shape[0] != height):
            self._reject(
                'wrong_size',
                f'{gray.shape[1]}x{gray.shape[0]}, expected {width or "any"}x{height or "any"}',
            )
            return
        if self._frame_shape is not None and gray.shape != self._frame_shape:
            self._reject(
                'wrong_size',
                f'{gray.shape[1]}x{gray.shape[0]} differs from the reference frames\' '
                f'{self._frame_shape[1]}x{self._frame_shape[0]}',
            )
            return
        try:
            detections = self._detector.detect(gray)
        except DetectionError as error:
            self._reject('wrong_size', str(error))
            return
        stamp = stamp_to_s(msg.header.stamp) or self.get_clock().now().nanoseconds * 1e-9
        gap = self._values['max_gap_s']
        if (
            gap > 0
            and self._tracker.reference_ready
            and self._last_stamp is not None
            and stamp - self._last_stamp > gap
        ):
            result = self._tracker.relocate(detections, self._reference_matcher())
            self._relocated += 1
        else:
            result = self._tracker.update(detections)
        self._last_stamp = stamp
        if result.state != 'waiting':
            self._frame_shape = gray.shape
        self._latency.append(time.perf_counter() - start)
        self._health.accept('frames')
        self._frames_since_status += 1
        self._frame_count += 1
        self._last_result = result
        if result.state != 'tracking':
            return
        frame = MarkerFrame(
            header=msg.header,
            n_markers=self._tracker.n_markers,
            n_tracked=result.n_tracked,
            positions=float32_array(result.positions),
            displacement=float32_array(result.displacement),
            tracked=result.tracked.tolist(),
        )
        self._pub_frame.publish(frame)
        outcome = self._taps.on_frame(
            result.displacement, result.tracked, stamp, rig_now(self.get_clock())
        )
        if isinstance(outcome, TapFailure):
            self._report_failure(outcome)
        elif outcome is not None:
            self._publish_tap(outcome, msg.header)
        every = self._values['debug_every_n']
        if every and self._frame_count % every == 0 and self._pub_debug.get_subscription_count():
            image = annotate(
                gray,
                result.positions,
                result.tracked,
                result.displacement,
                self._values['debug_full_scale_px'],
            )
            self._pub_debug.publish(
                numpy_to_image(image, 'bgr8', msg.header.stamp, msg.header.frame_id)
            )

    def _reference_matcher(self) -> ReferenceMatcher:
        """The single-frame matcher for the current reference (rebuilt when it changes)."""
        if self._matcher is None or self._matcher.lattice is not self._tracker.lattice:
            self._matcher = ReferenceMatcher(self._tracker.lattice)
        return self._matcher

    def _publish_tap(self, observation, header) -> None:
        msg = TapObservation(
            header=header,
            tap_id=observation.tap_id,
            n_markers=self._tracker.n_markers,
            n_tracked=observation.n_tracked,
            frames_averaged=observation.frames_averaged,
            displacement=float32_array(observation.displacement),
            sensor_pose=self._pose if self._pose is not None else Pose(),
            n_filled=observation.n_filled,
            filled=observation.filled.tolist(),
        )
        self._pub_tap.publish(msg)
        self._taps_emitted += 1
        self._taps_filled += observation.n_filled > 0

    def _report_failure(self, failure: TapFailure | None) -> None:
        if failure is None:
            return
        self._tap_failures[failure.reason] = self._tap_failures.get(failure.reason, 0) + 1
        self.get_logger().warning(
            f'no observation for tap {failure.tap_id} ({failure.reason}): {failure.message}'
        )

    def _on_tap_event(self, msg: TapEvent) -> None:
        if msg.phase == TapEvent.AT_DEPTH and not self._tracker.reference_ready:
            self._tap_failures['no_reference'] = self._tap_failures.get('no_reference', 0) + 1
            self.get_logger().warning(
                f'tap {msg.tap_id} at depth but the reference is not fixed yet: no observation'
            )
            return
        stamp = stamp_to_s(msg.header.stamp) or self.get_clock().now().nanoseconds * 1e-9
        self._report_failure(
            self._taps.on_event(msg.tap_id, msg.phase, stamp, rig_now(self.get_clock()))
        )

    def _on_pose(self, msg: PoseStamped) -> None:
        self._pose = msg.pose

    def _on_reset(self, request, response):
        self._tracker.reset()
        self._frame_shape = None
        self._report_failure(self._taps.cancel())
        response.success = True
        response.message = (
            f'reference cleared; the next {self._tracker.reference_frames} frames with '
            f'{self._tracker.n_markers} markers become the new reference'
        )
        self.get_logger().info(response.message)
        return response

    def _on_timer(self) -> None:
        # the tap timeout on the rig's time (simulated under use_sim_time); fps stays wall
        self._report_failure(self._taps.check_timeout(rig_now(self.get_clock())))
        now = time.monotonic()
        if now - self._last_status >= self._status_period:
            self._publish_status(now - self._last_status)
            self._last_status = now
            self._frames_since_status = 0

    def _publish_status(self, elapsed: float) -> None:
        result = self._last_result
        latency_ms = np.array(self._latency) * 1e3
        values = {
            'fps': f'{self._frames_since_status / elapsed:.1f}',
            'detect_track_ms_median': f'{np.median(latency_ms):.2f}' if len(latency_ms) else 'nan',
            'detect_track_ms_max': f'{latency_ms.max():.2f}' if len(latency_ms) else 'nan',
            'state': result.state if result else 'no frames',
            'markers_detected': result.n_detected if result else 0,
            'markers_tracked': result.n_tracked if result else 0,
            'markers_filled': result.n_filled if result else 0,
            'taps_with_filled_markers': self._taps_filled,
            'n_markers': self._tracker.n_markers,
            'taps_emitted': self._taps_emitted,
            'frames_relocated': self._relocated,
            **{
                f'reference_rejections.{k}': v
                for k, v in sorted(self._tracker.reference_rejections.items())
            },
            **{f'tap_failures.{k}': v for k, v in sorted(self._tap_failures.items())},
            **self._health.snapshot(),
        }
        min_tracked = self._taps.min_tracked
        if result is None:
            level, text = 'warn', 'no frames received'
        elif result.state != 'tracking':
            level, text = 'warn', result.message
        elif result.n_tracked < min_tracked:
            level, text = (
                'warn',
                f'only {result.n_tracked} of {self._tracker.n_markers} markers tracked',
            )
        else:
            level, text = 'ok', f'tracking {result.n_tracked} of {self._tracker.n_markers} markers'
        self._pub_status.publish(status_message(self.get_name(), level, text, values))


def main(args=None):
    return spin_node(lambda: TrackerNode(), args)


if __name__ == '__main__':
    main()
