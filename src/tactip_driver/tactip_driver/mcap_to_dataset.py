"""mcap_to_dataset: a recorded session's taps as an HDF5 tap data set (tactile_common.dataset).

ROS-free. Rows come from the TapObservation messages (displacements, tap_id,
sensor pose). Labels come from a CSV keyed by tap_id (columns position_mm,
orientation_deg, lroc, stimulus, contact; any subset), and whatever the CSV
leaves out from the sensor pose in the work frame and the stimulus plate of
the scene file: the nearest crest gives the stimulus, x minus its crest x the
position, the yaw (folded into [-90, 90) deg, a ridge looks the same turned by
180 deg) the orientation, and the stimulus's radius the LROC. ``contact`` is
true where the largest marker displacement exceeds a threshold.

Lost markers: the tracker fills them by the one rule (``tactile_common.lost_markers``)
and says how many in the observation's ``n_filled``, written per tap in the extra column
``n_filled`` (-1 for a recording made before the field existed). A displacement that
still holds NaN or inf (another producer) is filled here by the same rule, from the
reference lattice of a recorded MarkerFrame (``/tactip/displacement``: positions minus
displacement); without one such taps are skipped, counted with the reason.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from dataclasses import dataclass, field

import numpy as np
from tactile_common.conversions import stamp_to_ns, yaw_of
from tactile_common.dataset import (
    FILLED_COLUMN,
    DatasetError,
    DatasetWriter,
    add_period_argument,
    period_attrs,
)
from tactile_common.dataset import LABELS as LABEL_COLUMNS
from tactile_common.lost_markers import FillError, Neighbourhood, fill_lost
from tactile_common.plate import Plate, PlateError
from tqdm import tqdm

from tactile_common import topics

from .mcap_io import McapIoError, McapRecording, decode

OBSERVATION_TYPE = 'tactile_msgs/msg/TapObservation'
POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
FRAME_TYPE = 'tactile_msgs/msg/MarkerFrame'
#: Topics as a recording of the default namespace names them.
TAP_TOPIC = topics.resolved(topics.TAP_OBSERVATION)
POSE_TOPIC = topics.resolved(topics.ROBOT_POSE)
FRAME_TOPIC = topics.resolved(topics.DISPLACEMENT)


class ConversionError(Exception):
    """The recording or the labels cannot make a data set; the text says why."""


@dataclass
class Observation:
    tap_id: int
    stamp_ns: int
    displacement: np.ndarray
    pose: tuple | None  # (x, y, yaw) in the work frame, m and rad; None if unknown
    n_filled: int = -1  # markers the tracker filled; -1 = not known (an older recording)


@dataclass
class Report:
    observations: int = 0
    written: int = 0
    skipped: dict = field(default_factory=dict)
    #: Taps with filled lost markers, and the filled values (two per marker), by the tracker
    #: or here; taps whose count is not known (an older recording).
    filled_taps: int = 0
    filled_values: int = 0
    filled_unknown: int = 0

    def skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1


def _pose_of(pose) -> tuple | None:
    """(x, y, yaw), or None for the all-zero position that stands for an unknown pose (the
    quaternion of a default Pose is the identity, not zero)."""
    if pose.position.x == 0.0 and pose.position.y == 0.0 and pose.position.z == 0.0:
        return None
    return (pose.position.x, pose.position.y, yaw_of(pose.orientation))


def read_observations(
    path: str,
    tap_topic: str = TAP_TOPIC,
    pose_topic: str = POSE_TOPIC,
    report: Report | None = None,
    progress: bool = True,
) -> tuple[list[Observation], np.ndarray | None]:
    """The recording's tap observations, each with the sensor pose it carries or the last robot
    pose before it, and the tracker's reference positions ((n, 2) px, from the first recorded
    MarkerFrame; None when none was recorded)."""
    report = report or Report()
    try:
        recording = McapRecording(path)
    except McapIoError as error:
        raise ConversionError(str(error)) from error
    if recording.topics.get(tap_topic) != OBSERVATION_TYPE:
        listing = ', '.join(f'{t} ({k})' for t, k in sorted(recording.topics.items())) or 'none'
        raise ConversionError(
            f'{path} has no {OBSERVATION_TYPE} topic {tap_topic!r} (topics: {listing})'
        )
    wanted = [tap_topic] + ([pose_topic] if recording.topics.get(pose_topic) == POSE_TYPE else [])
    if recording.topics.get(FRAME_TOPIC) == FRAME_TYPE:
        wanted.append(FRAME_TOPIC)
    observations, seen, last_pose, reference = [], set(), None, None
    for message in tqdm(
        recording.messages(wanted), desc='reading taps', unit='msg', disable=not progress
    ):
        if message.topic == FRAME_TOPIC:
            if reference is None:
                reference = _reference_of(decode(message))
            continue
        decoded = decode(message)
        if message.topic == pose_topic:
            last_pose = _pose_of(decoded.pose)
            continue
        report.observations += 1
        if decoded.tap_id in seen:
            report.skip('duplicate tap_id')
            continue
        seen.add(decoded.tap_id)
        displacement = np.asarray(decoded.displacement, dtype=np.float32)
        if decoded.n_markers == 0 or displacement.shape != (2 * decoded.n_markers,):
            report.skip('displacement length is not 2 * n_markers')
            continue
        observations.append(
            Observation(
                int(decoded.tap_id),
                stamp_to_ns(decoded.header.stamp),
                displacement,
                _pose_of(decoded.sensor_pose) or last_pose,
                int(getattr(decoded, 'n_filled', -1)),
            )
        )
    if not recording.complete:
        print(
            f'mcap_to_dataset: warning: {path} has no footer (recording interrupted); '
            f'read up to its last complete chunk',
            file=sys.stderr,
        )
    return observations, reference


def _reference_of(frame) -> np.ndarray | None:
    """The reference positions a MarkerFrame implies (positions - displacement), if whole."""
    positions = np.asarray(frame.positions, dtype=np.float64).reshape(-1, 2)
    reference = positions - np.asarray(frame.displacement, dtype=np.float64).reshape(-1, 2)
    if len(reference) < 2 or not np.isfinite(reference).all():
        return None
    return reference


def fill_observation(observation: Observation, reference: Neighbourhood | None) -> str | None:
    """Fill a NaN/inf displacement in place by the one rule; the reason it cannot be."""
    rows = observation.displacement.reshape(-1, 2)
    lost = ~np.isfinite(rows).all(axis=1)
    if not lost.any():
        return None
    if reference is None or reference.n_markers != len(rows):
        return (
            'NaN displacement and no MarkerFrame of this reference in the recording to fill it '
            f'from (record {FRAME_TOPIC})'
        )
    try:
        observation.displacement = fill_lost(rows, reference, lost).reshape(-1).astype(np.float32)
    except FillError as error:
        return f'NaN displacement: {error}'
    observation.n_filled = max(observation.n_filled, 0) + int(lost.sum())
    return None


def read_labels(path: str) -> dict[int, dict]:
    """tap_id -> {column: value} from a CSV with a tap_id column and any of the label columns."""
    try:
        handle = open(path, newline='', encoding='utf-8')
    except OSError as error:
        raise ConversionError(f'cannot read labels {path}: {error}') from error
    labels = {}
    with handle:
        reader = csv.DictReader(handle)
        columns = set(reader.fieldnames or ())
        if 'tap_id' not in columns:
            raise ConversionError(
                f'{path}: no tap_id column (columns: {", ".join(sorted(columns)) or "none"})'
            )
        unknown = columns - {'tap_id', *LABEL_COLUMNS}
        if unknown:
            raise ConversionError(
                f'{path}: unknown columns {", ".join(sorted(unknown))}; '
                f'known: tap_id, {", ".join(LABEL_COLUMNS)}'
            )
        for line, row in enumerate(reader, start=2):
            try:
                tap_id = int(row['tap_id'])
                values = {}
                for name in LABEL_COLUMNS:
                    text = (row.get(name) or '').strip()
                    if not text:
                        continue
                    if name == 'stimulus':
                        values[name] = int(text)
                    elif name == 'contact':
                        if text.lower() not in ('1', '0', 'true', 'false'):
                            raise ValueError(f'contact must be 1/0/true/false, got {text!r}')
                        values[name] = text.lower() in ('1', 'true')
                    else:
                        values[name] = float(text)
            except (TypeError, ValueError) as error:
                raise ConversionError(f'{path} line {line}: {error}') from error
            if tap_id in labels:
                raise ConversionError(f'{path} line {line}: tap_id {tap_id} appears twice')
            labels[tap_id] = values
    return labels


def label_row(
    observation: Observation, given: dict, plate: Plate | None, contact_threshold_px: float
) -> dict | None:
    """All five labels of one tap, or None when neither the CSV nor the pose supplies them."""
    row = dict(given)
    if 'contact' not in row:
        magnitudes = np.hypot(observation.displacement[0::2], observation.displacement[1::2])
        row['contact'] = bool(magnitudes.max() > contact_threshold_px)
    missing = [
        name for name in ('position_mm', 'orientation_deg', 'lroc', 'stimulus') if name not in row
    ]
    if not missing:
        return row
    if observation.pose is None or plate is None:
        return None
    x, _, yaw = observation.pose
    label = plate.label(x, yaw, row.get('stimulus'))
    row.setdefault('stimulus', label.stimulus)
    row.setdefault('position_mm', label.position_mm)
    row.setdefault('orientation_deg', label.orientation_deg)
    row.setdefault('lroc', label.lroc)
    return row


def load_plate(path) -> Plate:
    """The stimulus plate of a scene file (default: the one installed with tactile_common)."""
    try:
        return Plate.load(path)
    except PlateError as error:
        raise ConversionError(str(error)) from error


def convert(
    recording: str,
    out: str,
    labels: str | None = None,
    scene_path: str | None = None,
    tap_topic: str = TAP_TOPIC,
    pose_topic: str = POSE_TOPIC,
    contact_threshold_px: float = 1.0,
    overwrite: bool = False,
    progress: bool = True,
    periods=(),
) -> Report:
    """Write the data set ``out`` from ``recording``; returns what was written and skipped.

    ``periods``: the labels' declared periods, (column, period or None) pairs, stored with
    the set (``tactile_common.dataset.period_attrs``). An orientation period other than 180
    deg needs every tap's orientation from ``labels``: pose labels are folded for ridges.
    """
    if os.path.exists(out) and not overwrite:
        raise ConversionError(f'{out} already exists; choose another name or allow overwriting')
    report = Report()
    observations, reference = read_observations(recording, tap_topic, pose_topic, report, progress)
    lattice = None if reference is None else Neighbourhood(reference)
    if not observations:
        raise ConversionError(f'{recording}: no usable tap observations on {tap_topic}')
    given = read_labels(labels) if labels else {}
    needs_scene = any(
        observation.tap_id not in given or set(LABEL_COLUMNS[:4]) - set(given[observation.tap_id])
        for observation in observations
    )
    declared = dict(periods)
    if 'orientation_deg' in declared and declared['orientation_deg'] != 180.0:
        from_pose = sum('orientation_deg' not in given.get(o.tap_id, {}) for o in observations)
        if from_pose:
            raise ConversionError(
                f'--period orientation_deg={declared["orientation_deg"]}: {from_pose} taps '
                'would take their orientation from the pose, which the plate folds into '
                '[-90, 90) deg (its stimuli are ridges); give orientation_deg in --labels'
            )
    plate = load_plate(scene_path) if needs_scene else None
    n_markers = observations[0].displacement.shape[0] // 2
    columns = {name: [] for name in ('displacement', FILLED_COLUMN) + LABEL_COLUMNS}
    for observation in observations:
        if observation.displacement.shape[0] != 2 * n_markers:
            report.skip(f'not {n_markers} markers like the first tap')
            continue
        refused = fill_observation(observation, lattice)
        if refused:
            report.skip(refused)
            continue
        row = label_row(
            observation, given.get(observation.tap_id, {}), plate, contact_threshold_px
        )
        if row is None:
            report.skip('no labels in the CSV and no sensor pose')
            continue
        columns['displacement'].append(observation.displacement)
        columns[FILLED_COLUMN].append(observation.n_filled)
        report.filled_taps += observation.n_filled > 0
        report.filled_values += 2 * max(observation.n_filled, 0)
        report.filled_unknown += observation.n_filled < 0
        for name in LABEL_COLUMNS:
            columns[name].append(row[name])
    if not columns['displacement']:
        raise ConversionError(f'no tap of {recording} could be labelled: {report.skipped}')
    params = {
        'recording': os.path.abspath(recording),
        'labels': os.path.abspath(labels) if labels else None,
        'scene': os.path.abspath(scene_path) if scene_path else ('default' if plate else None),
        'tap_topic': tap_topic,
        'pose_topic': pose_topic,
        'contact_threshold_px': contact_threshold_px,
        'lost_markers': 'filled: the mean displacement of the measured reference neighbours '
        '(tactile_common.lost_markers), counted per tap in extra/n_filled (-1 = not known)',
    }
    try:
        writer = DatasetWriter(
            out,
            n_markers=n_markers,
            attrs={'source': 'recording', 'params_json': params, **period_attrs(periods)},
            extra_columns={FILLED_COLUMN: 'int'},
        )
        with writer:
            writer.append(
                np.stack(columns['displacement']),
                *(columns[name] for name in LABEL_COLUMNS),
                extra={FILLED_COLUMN: columns[FILLED_COLUMN]},
            )
            report.written = writer.n_written
            writer.finish()
    except DatasetError as error:
        raise ConversionError(str(error)) from error
    return report


def main(args=None) -> int:
    parser = argparse.ArgumentParser(
        prog='mcap_to_dataset',
        description='Convert a recording\'s TapObservations into an HDF5 tap data set.',
        epilog='Exit code 0 when written, 2 on bad input, 130 when interrupted (Ctrl-C).',
    )
    parser.add_argument('recording', help='the .mcap file (written by `record`)')
    parser.add_argument('--out', required=True, help='the .h5 data set to write')
    parser.add_argument(
        '--labels',
        help='CSV with a tap_id column and any of '
        + ', '.join(LABEL_COLUMNS)
        + '; labels it leaves out come from the sensor pose',
    )
    parser.add_argument(
        '--scene',
        help='scene YAML of the stimulus plate for pose labels (default: the one installed '
        'with tactile_common, share/tactile_common/config/sim_scene.yaml)',
    )
    parser.add_argument('--tap-topic', default=TAP_TOPIC)
    parser.add_argument(
        '--pose-topic',
        default=POSE_TOPIC,
        help='robot pose topic used for taps whose observation carries no sensor pose',
    )
    parser.add_argument(
        '--contact-threshold-px',
        type=float,
        default=1.0,
        help='contact = largest marker displacement above this, px (unless the CSV says)',
    )
    parser.add_argument('--overwrite', action='store_true')
    add_period_argument(parser)
    options = parser.parse_args(args)
    try:
        report = convert(
            options.recording,
            options.out,
            options.labels,
            options.scene,
            options.tap_topic,
            options.pose_topic,
            options.contact_threshold_px,
            options.overwrite,
            periods=options.periods,
        )
    except ConversionError as error:
        print(f'mcap_to_dataset: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f'mcap_to_dataset: interrupted; {options.out} not written (a data set is renamed '
            'into place only when complete): run the same command again',
            file=sys.stderr,
        )
        return 130
    skipped = ', '.join(f'{count} {reason}' for reason, count in report.skipped.items()) or 'none'
    print(
        f'mcap_to_dataset: {report.written} taps of {report.observations} written to '
        f'{options.out}; '
        f'skipped: {skipped}'
    )
    unknown = f'; not known for {report.filled_unknown} taps' if report.filled_unknown else ''
    print(
        f'mcap_to_dataset: lost markers filled from their neighbours: {report.filled_values} '
        f'values in {report.filled_taps} taps{unknown}'
    )
    print(
        json.dumps(
            {
                'written': report.written,
                'observations': report.observations,
                'skipped': report.skipped,
                'filled_taps': report.filled_taps,
                'filled_values': report.filled_values,
                'filled_unknown': report.filled_unknown,
            }
        )
    )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
