"""--period COLUMN=PERIOD: parsed once, stored by every converter with the set it makes."""

import argparse

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from tactile_common.dataset import (
    DatasetError,
    DatasetWriter,
    add_period_argument,
    load_dataset,
    parse_period,
    period_attrs,
)
from tactip_driver.mcap_io import McapRecorder
from tactip_driver.mcap_to_dataset import ConversionError, convert
from tactip_driver.mcap_to_dataset import main as mcap_to_dataset

from sim_tactip import generate_dataset
from tactile_msgs.msg import TapObservation


@pytest.mark.parametrize(
    'text, expected',
    [
        ('orientation_deg=360', ('orientation_deg', 360.0)),
        ('orientation_deg=180', ('orientation_deg', 180.0)),
        (' orientation_deg = None ', ('orientation_deg', None)),
        ('lroc=none', ('lroc', None)),
    ],
)
def test_parse_period(text, expected):
    assert parse_period(text) == expected


@pytest.mark.parametrize(
    'text', ['orientation_deg', 'stimulus=9', 'orientation_deg=-1', 'orientation_deg=inf', '=360']
)
def test_parse_period_refuses_naming_the_choices(text):
    with pytest.raises(ValueError, match='--period'):
        parse_period(text)


def test_the_option_parses_repeated_declarations_and_refuses_bad_ones(capsys):
    parser = argparse.ArgumentParser()
    add_period_argument(parser)
    args = parser.parse_args(['--period', 'orientation_deg=360', '--period', 'lroc=none'])
    assert dict(args.periods) == {'orientation_deg': 360.0, 'lroc': None}
    assert parser.parse_args([]).periods == []
    with pytest.raises(SystemExit):
        parser.parse_args(['--period', 'orientation_deg=ridge'])
    assert 'positive number or none' in capsys.readouterr().err


def test_sets_without_a_declaration_are_the_files_they_were(tmp_path):
    assert period_attrs([]) == {}
    with DatasetWriter(tmp_path / 'a.h5', n_markers=1, attrs=period_attrs([])) as writer:
        writer.append(np.zeros((1, 2)), [0], [0], [0], [1], [True])
        writer.finish()
    data = load_dataset(tmp_path / 'a.h5')
    assert 'periods_json' not in data.attrs and data.periods == {}


def test_a_malformed_declaration_is_a_clear_error(tmp_path):
    attrs = {'periods_json': '{"orientation_deg": -5}'}
    with DatasetWriter(tmp_path / 'bad.h5', n_markers=1, attrs=attrs) as writer:
        writer.append(np.zeros((1, 2)), [0], [0], [0], [1], [True])
        writer.finish()
    with pytest.raises(DatasetError, match='malformed periods_json'):
        _ = load_dataset(tmp_path / 'bad.h5').periods


def test_generate_dataset_stores_the_period(tmp_path):
    out = tmp_path / 'edge.h5'
    argv = ['--stimuli', '5', '--taps-per-stimulus', '2', '--quiet', '--out', str(out)]
    assert generate_dataset.main(argv + ['--period', 'orientation_deg=360']) == 0
    assert load_dataset(out).periods == {'orientation_deg': 360.0}


def recording(path, n=3):
    """A recording of ``n`` TapObservations of 4 markers, tap ids 1..n, with no pose."""
    with McapRecorder(str(path)) as recorder:
        recorder.add_topic('/tactip/tap', 'tactile_msgs/msg/TapObservation')
        for tap_id in range(1, n + 1):
            msg = TapObservation(
                tap_id=tap_id,
                n_markers=4,
                n_tracked=4,
                frames_averaged=5,
                displacement=(np.sin(np.arange(8) + tap_id) * 2).tolist(),
            )
            recorder.write('/tactip/tap', serialize_message(msg), 1000 * tap_id)
    return path


def test_mcap_to_dataset_stores_the_period_of_labelled_taps(tmp_path):
    run = recording(tmp_path / 'run.mcap')
    labels = tmp_path / 'labels.csv'
    rows = [f'{i},1.0,{angle},0.5,1' for i, angle in ((1, 170), (2, -170), (3, 10))]
    labels.write_text('tap_id,position_mm,orientation_deg,lroc,stimulus\n' + '\n'.join(rows))
    out = tmp_path / 'edge.h5'
    argv = [str(run), '--out', str(out), '--labels', str(labels)]
    assert mcap_to_dataset(argv + ['--period', 'orientation_deg=360']) == 0
    data = load_dataset(out)
    assert data.periods == {'orientation_deg': 360.0}
    np.testing.assert_allclose(data.orientation_deg, [170, -170, 10])


def test_mcap_to_dataset_refuses_an_edge_period_for_pose_labels(tmp_path):
    run = recording(tmp_path / 'run.mcap')
    with pytest.raises(ConversionError, match='folds into'):
        convert(
            str(run), str(tmp_path / 'x.h5'), progress=False, periods=[('orientation_deg', 360.0)]
        )
    assert not (tmp_path / "x.h5").exists()
