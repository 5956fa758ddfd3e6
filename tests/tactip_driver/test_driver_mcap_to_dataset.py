"""mcap_to_dataset: TapObservations of a recording to the HDF5 tap data set, labelled by CSV or
pose."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseStamped
from rclpy.serialization import serialize_message
from tactile_common.dataset import load_dataset
from tactile_common.plate import Plate
from tactip_driver.mcap_io import McapRecorder
from tactip_driver.mcap_to_dataset import ConversionError, convert, main

from tactile_msgs.msg import TapObservation

N_MARKERS = 127


def pose(x, y, z, yaw):
    p = Pose()
    p.position.x, p.position.y, p.position.z = x, y, z
    p.orientation.z, p.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return p


def displacement(tap_id, scale=2.0):
    return (np.sin(np.arange(2 * N_MARKERS) + tap_id) * scale).astype(np.float32)


def write_recording(path, taps, robot_poses=()):
    """taps: (tap_id, sensor Pose or None, scale); robot_poses: (log_time, Pose) on /robot/pose."""
    with McapRecorder(str(path)) as recorder:
        recorder.add_topic('/tactip/tap', 'tactile_msgs/msg/TapObservation')
        recorder.add_topic('/robot/pose', 'geometry_msgs/msg/PoseStamped')
        events = [(time, 'pose', p) for time, p in robot_poses]
        events += [(1000 * (i + 1), 'tap', tap) for i, tap in enumerate(taps)]
        for time, kind, item in sorted(events, key=lambda e: e[0]):
            if kind == 'pose':
                recorder.write('/robot/pose', serialize_message(PoseStamped(pose=item)), time)
                continue
            tap_id, sensor_pose, scale = item
            msg = TapObservation(
                tap_id=tap_id,
                n_markers=N_MARKERS,
                n_tracked=N_MARKERS,
                frames_averaged=5,
                displacement=displacement(tap_id, scale).tolist(),
                sensor_pose=sensor_pose or Pose(),
            )
            recorder.write('/tactip/tap', serialize_message(msg), time)


def test_labels_from_a_csv_keyed_by_tap_id(tmp_path):
    run = tmp_path / 'run.mcap'
    write_recording(run, [(7, None, 2.0), (8, None, 0.1), (9, None, 2.0)])
    labels = tmp_path / 'labels.csv'
    labels.write_text(
        'tap_id,position_mm,orientation_deg,lroc,stimulus,contact\n'
        '9,-3.5,45,0.3,5,true\n7,1.25,-10,1.2,7,1\n8,14,80,2.1,9,0\n'
    )
    out = tmp_path / 'run.h5'
    report = convert(str(run), str(out), labels=str(labels), progress=False)
    assert report.written == 3 and report.skipped == {}
    data = load_dataset(str(out))
    assert data.attrs['source'] == 'recording' and data.n_markers == N_MARKERS
    np.testing.assert_allclose(data.position_mm, [1.25, 14, -3.5])
    np.testing.assert_allclose(data.orientation_deg, [-10, 80, 45])
    assert data.stimulus.tolist() == [7, 9, 5] and data.contact.tolist() == [True, False, True]
    np.testing.assert_array_equal(data.displacement[0], displacement(7))
    assert data.params['labels'].endswith('labels.csv')


def test_labels_from_the_sensor_pose_and_the_scene_plate(tmp_path):
    scene = Plate.load()  # the converter needs only the plate, not the simulator
    run = tmp_path / 'run.mcap'
    # Tap 1 carries its pose; tap 2 has none and takes the last /robot/pose before it; tap 3 has no
    # pose at all.
    write_recording(
        run,
        [(1, pose(0.0035, 0.01, 0.006, math.radians(30)), 2.0), (2, None, 0.2), (3, None, 2.0)],
        robot_poses=[(1500, pose(scene.crest_x(6) - 0.006, -0.02, 0.006, math.radians(120)))],
    )
    out = tmp_path / 'run.h5'
    report = convert(str(run), str(out), progress=False)
    assert report.written == 3
    data = load_dataset(str(out))
    assert data.stimulus.tolist() == [5, 6, 6]
    # 120 deg folds to -60 with the position negated: a half turn sees the same ridge from the
    # other side.
    np.testing.assert_allclose(data.position_mm, [3.5, 6.0, 6.0], atol=1e-4)
    np.testing.assert_allclose(data.orientation_deg, [30.0, -60.0, -60.0], atol=1e-4)
    np.testing.assert_allclose(data.lroc, [scene.lroc(5), scene.lroc(6), scene.lroc(6)], rtol=1e-6)
    assert data.contact.tolist() == [True, False, True]


def test_taps_with_neither_labels_nor_pose_are_skipped_and_counted(tmp_path):
    run = tmp_path / 'run.mcap'
    write_recording(run, [(1, pose(0.0, 0.0, 0.006, 0.0), 2.0), (2, None, 2.0), (1, None, 2.0)])
    report = convert(str(run), str(tmp_path / 'out.h5'), progress=False)
    assert report.written == 1
    assert report.skipped == {'duplicate tap_id': 1, 'no labels in the CSV and no sensor pose': 1}


def test_errors_are_clear_and_exit_with_2(tmp_path, capsys):
    empty = tmp_path / 'empty.mcap'
    with McapRecorder(str(empty)) as recorder:
        recorder.add_topic('/robot/pose', 'geometry_msgs/msg/PoseStamped')
    assert main([str(empty), '--out', str(tmp_path / 'x.h5')]) == 2
    assert 'no tactile_msgs/msg/TapObservation topic' in capsys.readouterr().err
    run = tmp_path / 'run.mcap'
    write_recording(run, [(1, None, 2.0)])
    bad = tmp_path / 'bad.csv'
    bad.write_text('tap_id,position_mm,colour\n1,2,red\n')
    with pytest.raises(ConversionError, match='unknown columns colour'):
        convert(str(run), str(tmp_path / 'x.h5'), labels=str(bad), progress=False)
    bad.write_text('tap_id,contact\n1,maybe\n')
    with pytest.raises(ConversionError, match='line 2: contact must be'):
        convert(str(run), str(tmp_path / 'x.h5'), labels=str(bad), progress=False)
    with pytest.raises(ConversionError, match='could be labelled'):
        convert(str(run), str(tmp_path / 'x.h5'), progress=False)
    (tmp_path / 'exists.h5').write_bytes(b'')
    with pytest.raises(ConversionError, match='already exists'):
        convert(str(run), str(tmp_path / 'exists.h5'), progress=False)


def test_cli_writes_and_reports(tmp_path, capsys):
    run = tmp_path / 'run.mcap'
    write_recording(run, [(4, pose(-0.070, 0.0, 0.006, 0.0), 2.0)])
    assert main([str(run), '--out', str(tmp_path / 'out.h5')]) == 0
    assert '1 taps of 1 written' in capsys.readouterr().out
    assert load_dataset(str(tmp_path / 'out.h5')).stimulus.tolist() == [4]


def lossy_recording(path, with_frame):
    """Tap 1: the tracker filled 3 markers (n_filled, filled); tap 2 holds NaN for two markers
    (another producer); with_frame: a MarkerFrame gives the reference lattice."""
    from marker_tracker.synthetic import dome_positions

    from tactile_msgs.msg import MarkerFrame

    reference = dome_positions(N_MARKERS, (320.0, 240.0), spacing=30.0, dome_radius=200.0)
    shift = (reference - 320.0) @ np.array([[0.02, 0.0], [0.01, 0.03]])
    holed = shift.copy()
    holed[[10, 50]] = np.nan
    filled = np.zeros(N_MARKERS, bool)
    filled[[3, 4, 5]] = True
    taps = [
        TapObservation(
            tap_id=1,
            n_markers=N_MARKERS,
            n_tracked=N_MARKERS - 3,
            n_filled=3,
            filled=filled.tolist(),
            displacement=shift.ravel().astype(np.float32).tolist(),
        ),
        TapObservation(
            tap_id=2,
            n_markers=N_MARKERS,
            n_tracked=N_MARKERS,
            displacement=holed.ravel().astype(np.float32).tolist(),
        ),
    ]
    with McapRecorder(str(path)) as recorder:
        recorder.add_topic('/tactip/tap', 'tactile_msgs/msg/TapObservation')
        if with_frame:
            recorder.add_topic('/tactip/displacement', 'tactile_msgs/msg/MarkerFrame')
            frame = MarkerFrame(
                n_markers=N_MARKERS,
                positions=(reference + 1.0).ravel().astype(np.float32).tolist(),
                displacement=np.ones(2 * N_MARKERS, np.float32).tolist(),
            )
            recorder.write('/tactip/displacement', serialize_message(frame), 500)
        for time, tap in enumerate(taps, start=1):
            recorder.write('/tactip/tap', serialize_message(tap), 1000 * time)
    return reference, shift


def test_filled_counts_are_written_and_nan_is_filled_by_the_one_rule(tmp_path, capsys):
    from tactile_common.lost_markers import fill_lost

    run = tmp_path / 'run.mcap'
    reference, shift = lossy_recording(run, with_frame=True)
    labels = tmp_path / 'labels.csv'
    labels.write_text('tap_id,position_mm,orientation_deg,lroc,stimulus\n1,0,0,1,5\n2,1,0,1,5\n')
    out = tmp_path / 'run.h5'
    assert main([str(run), '--out', str(out), '--labels', str(labels)]) == 0
    printed = capsys.readouterr().out
    data = load_dataset(str(out))
    assert data.extra['n_filled'].tolist() == [3, 2]
    assert np.isfinite(data.displacement).all()
    holed = shift.copy()
    holed[[10, 50]] = np.nan
    expected = fill_lost(holed.astype(np.float32), reference)
    np.testing.assert_allclose(data.displacement[1].reshape(-1, 2), expected, atol=1e-3)
    np.testing.assert_allclose(data.displacement[1].reshape(-1, 2), shift, atol=1e-3)  # linear
    assert 'lost markers filled from their neighbours: 10 values in 2 taps' in printed
    from tactile_common import lost_markers
    from tactip_driver import mcap_to_dataset

    assert mcap_to_dataset.fill_lost is lost_markers.fill_lost  # the one rule, not a copy
    assert '"filled_values": 10' in printed


def test_nan_without_a_reference_is_skipped_with_the_reason(tmp_path):
    run = tmp_path / 'run.mcap'
    lossy_recording(run, with_frame=False)
    labels = tmp_path / 'labels.csv'
    labels.write_text('tap_id,position_mm,orientation_deg,lroc,stimulus\n1,0,0,1,5\n2,1,0,1,5\n')
    report = convert(str(run), str(tmp_path / 'run.h5'), labels=str(labels), progress=False)
    assert report.written == 1 and list(report.skipped) == [
        'NaN displacement and no MarkerFrame of this reference in the recording to fill it from '
        '(record /tactip/displacement)'
    ]


def test_a_recording_from_before_n_filled_counts_it_as_not_known(tmp_path, monkeypatch):
    from tactip_driver import mcap_io

    definition = mcap_io.message_definition

    def old(full_name):  # the TapObservation schema before the lost-marker fields
        text = definition(full_name)
        if full_name != 'tactile_msgs/msg/TapObservation':
            return text
        return '\n'.join(line for line in text.splitlines() if 'filled' not in line.split('#')[0])

    monkeypatch.setattr(mcap_io, 'message_definition', old)
    run = tmp_path / 'old.mcap'
    write_recording(run, [(7, None, 2.0)])
    monkeypatch.setattr(mcap_io, 'message_definition', definition)
    labels = tmp_path / 'labels.csv'
    labels.write_text('tap_id,position_mm,orientation_deg,lroc,stimulus\n7,0,0,1,5\n')
    report = convert(str(run), str(tmp_path / 'old.h5'), labels=str(labels), progress=False)
    assert report.written == 1 and report.filled_unknown == 1 and report.filled_taps == 0
    assert load_dataset(str(tmp_path / 'old.h5')).extra['n_filled'].tolist() == [-1]
