"""images_to_dataset on a lab-style folder made by the simulation: frames + a labels table."""

import csv
import json
import os

import cv2
import numpy as np
import pytest
from marker_tracker.correspondence import rotation_matrix
from tactile_common.dataset import load_dataset, partial_path

from marker_tracker import images_to_dataset

sim_module = pytest.importorskip('sim_tactip.sim', reason='sim_tactip is not built')

TAPS = 24
BAD = {3: 'missing_file', 7: 'unreadable_image', 11: 'wrong_size'}


@pytest.fixture(scope='module')
def folder(tmp_path_factory):
    """init.png, tap_NNN.png and targets.csv in the Bristol collection scripts' layout, with the
    true marker positions of every frame."""
    root = tmp_path_factory.mktemp('rig')
    rng = np.random.default_rng(4)
    noise = sim_module.NoiseModel(marker_sigma_px=0.5, frames=1)
    with sim_module.TacTipSim(seed=4, noise=noise) as sim:
        rest = sim.reference_positions() + rng.normal(0, 0.5, (sim.n_markers, 2))
        cv2.imwrite(str(root / 'init.png'), sim.render(rest))
        positions = rng.uniform(-12, 12, TAPS)
        orientations = rng.uniform(-90, 90, TAPS)
        truth = {}
        rows = []
        for i in range(TAPS):
            displacement, _ = sim.tap_batch(5, positions[i : i + 1], orientations[i : i + 1], 4.0)
            tap = sim.reference_positions() + displacement.reshape(-1, 2)
            # The skin slides and twists a little under each tap (up to 1.2 spacings, 6 deg).
            angle = np.deg2rad(rng.uniform(-6, 6))
            shift = rng.uniform(-25, 25, 2)
            tap = (tap - [320, 240]) @ rotation_matrix(angle).T + [320, 240] + shift
            name = f'tap_{i:03d}.png'
            truth[name] = tap
            if BAD.get(i) == 'missing_file':
                pass
            elif BAD.get(i) == 'unreadable_image':
                (root / name).write_bytes(b'\x89PNG\r\n\x1a\n not really')
            elif BAD.get(i) == 'wrong_size':
                cv2.imwrite(str(root / name), cv2.resize(sim.render(tap), (320, 240)))
            else:
                cv2.imwrite(str(root / name), cv2.cvtColor(sim.render(tap), cv2.COLOR_GRAY2BGR))
            pose = [0.0, positions[i], 3.0, 0.0, 0.0, orientations[i]]
            move = [0.0, 0.0, -5.0, 0.0, 0.0, 0.0]
            rows.append([name, *pose, *move, 'ok'])
    with open(root / 'targets.csv', 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                'image_name',
                *[f'pose_{k}' for k in range(1, 7)],
                *[f'move_{k}' for k in range(1, 7)],
            ]
            + ['note']
        )
        writer.writerows(rows)
    return root, truth, rest, positions, orientations


def convert(root, out, *extra):
    return images_to_dataset.main(
        [
            '--images', str(root), '--labels', str(root / 'targets.csv'),
            '--reference', str(root / 'init.png'), '--markers', '127',
            '--map', 'position_mm=pose_2', '--map', 'orientation_deg=pose_6',
            '--out', str(out), '--quiet', '--batch', '5', *extra,
        ]
    )  # fmt: skip


def test_folder_converts_with_refusals_named_and_displacements_true(folder, tmp_path, capsys):
    root, truth, rest, positions, orientations = folder
    out = tmp_path / 'rig.h5'
    assert convert(root, out) == 0
    printed = capsys.readouterr().out
    for i, reason in BAD.items():
        assert f'tap_{i:03d}.png: {reason}' in printed
    data = load_dataset(out)
    good = [i for i in range(TAPS) if i not in BAD]
    assert len(data) == len(good) and data.attrs['source'] == 'images'
    assert list(data.extra['source_image']) == [f'tap_{i:03d}.png' for i in good]
    assert (data.extra['n_matched'] == 127).all()
    np.testing.assert_allclose(data.position_mm, positions[good], rtol=1e-6)
    np.testing.assert_allclose(data.orientation_deg, orientations[good], rtol=1e-6)
    np.testing.assert_allclose(data.extra['move_3'], -5.0)
    assert 'pose_1' in data.extra and 'pose_2' not in data.extra and 'note' not in data.extra
    assert np.isnan(data.lroc).all() and (data.stimulus == 0).all() and data.contact.all()
    expected = np.array([(truth[f'tap_{i:03d}.png'] - rest).ravel() for i in good])
    error = np.abs(data.displacement - expected)
    assert error.mean() < 0.25 and error.max() < 2.0  # detection error only
    assert np.abs(expected).max() > 40  # the skin really moved more than a spacing
    report = json.loads((tmp_path / 'rig.h5.report.json').read_text())
    assert report['taps_written'] == len(good) and report['taps_refused'] == len(BAD)
    assert report['refused_by_reason']['wrong_size'] == 1
    assert report['markers_matched']['taps_with_all'] == len(good)


def test_an_interrupted_conversion_resumes_to_the_same_file(folder, tmp_path, monkeypatch):
    root = folder[0]
    whole = tmp_path / 'whole.h5'
    assert convert(root, whole) == 0
    out = tmp_path / 'resumed.h5'
    original = images_to_dataset.RowConverter.__call__

    def interrupt(self, row, index):
        if index == 13:
            raise KeyboardInterrupt
        return original(self, row, index)

    monkeypatch.setattr(images_to_dataset.RowConverter, '__call__', interrupt)
    assert convert(root, out) == 130
    assert not out.exists() and os.path.exists(partial_path(out))
    monkeypatch.setattr(images_to_dataset.RowConverter, '__call__', original)
    assert convert(root, out) == 0
    a, b = load_dataset(whole), load_dataset(out)
    np.testing.assert_array_equal(a.displacement, b.displacement)
    assert list(a.extra['source_image']) == list(b.extra['source_image'])
    report = json.loads((tmp_path / 'resumed.h5.report.json').read_text())
    assert report['taps_refused'] == len(BAD)  # refusals before the interruption kept


@pytest.mark.parametrize(
    'change,message',
    [
        (['--image-column', 'frame'], 'no image column'),
        (['--map', 'position_mm=pose_9'], 'has no column pose_9'),
        (['--min-matched', '0'], '--min-matched must be'),
    ],
)
def test_bad_arguments_are_refused_with_the_reason(folder, tmp_path, capsys, change, message):
    assert convert(folder[0], tmp_path / 'x.h5', *change) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'x.h5').exists()


def test_a_reference_that_is_no_lattice_is_refused(folder, tmp_path, capsys):
    root = folder[0]
    noise = np.random.default_rng(0).integers(0, 256, (480, 640), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / 'noise.png'), noise)
    code = images_to_dataset.main(
        [
            '--images', str(root), '--labels', str(root / 'targets.csv'),
            '--reference', str(tmp_path / 'noise.png'), '--out', str(tmp_path / 'x.h5'),
        ]
    )  # fmt: skip
    assert code == 2 and '--suggest' in capsys.readouterr().err


def test_an_existing_output_is_not_overwritten(folder, tmp_path, capsys):
    out = tmp_path / 'rig.h5'
    out.write_bytes(b'keep me')
    assert convert(folder[0], out) == 2 and 'already exists' in capsys.readouterr().err
    assert out.read_bytes() == b'keep me'
