"""images_to_dataset on a lab-style folder made by the simulation: frames + a labels table."""

import csv
import json
import os

import cv2
import numpy as np
import pytest
from marker_tracker.correspondence import rotation_matrix
from marker_tracker.detection import DetectorConfig, save_detector_config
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
    noise = np.random.default_rng(0).integers(0, 256, (120, 160), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / 'noise.png'), noise)
    config = tmp_path / 'defaults.yaml'  # given, so no suggestion is swept over the noise
    save_detector_config(DetectorConfig(), config)
    code = images_to_dataset.main(
        [
            '--images', str(root), '--labels', str(root / 'targets.csv'),
            '--reference', str(tmp_path / 'noise.png'), '--out', str(tmp_path / 'x.h5'),
            '--markers', '127', '--detector', str(config),
        ]
    )  # fmt: skip
    assert code == 2 and '--suggest' in capsys.readouterr().err


def test_an_existing_output_is_not_overwritten(folder, tmp_path, capsys):
    out = tmp_path / 'rig.h5'
    out.write_bytes(b'keep me')
    assert convert(folder[0], out) == 2 and 'already exists' in capsys.readouterr().err
    assert out.read_bytes() == b'keep me'


#: Pins hidden per tap of the lossy folder (interior, rim, a patch) and a tap below the gate.
HIDDEN = {0: [], 1: [20], 2: [100, 110, 126], 3: [0, 1, 2, 7, 8], 4: list(range(60, 100))}


@pytest.fixture(scope='module')
def lossy_folder(tmp_path_factory):
    """Five tap frames with pins missing (as under a sharp edge or at the clipped rim)."""
    root = tmp_path_factory.mktemp('lossy')
    noise = sim_module.NoiseModel(marker_sigma_px=0.3, frames=1)
    with sim_module.TacTipSim(seed=5, noise=noise) as sim:
        rest = sim.reference_positions()
        cv2.imwrite(str(root / 'init.png'), sim.render(rest))
        truth = []
        for i, hidden in HIDDEN.items():
            displacement, _ = sim.tap_batch(5, np.array([2.0 * i - 4]), np.array([20.0]), 4.0)
            tap = rest + displacement.reshape(-1, 2)
            truth.append(tap - rest)
            drawn = tap.copy()
            drawn[hidden] = -1000.0  # off the frame: not drawn
            cv2.imwrite(str(root / f'tap_{i}.png'), sim.render(drawn))
    (root / 'targets.csv').write_text(
        'image_name,pose_2\n' + ''.join(f'tap_{i}.png,{i}\n' for i in HIDDEN)
    )
    return root, truth


def test_lost_markers_are_filled_by_the_one_rule_counted_and_reported(
    lossy_folder, tmp_path, capsys
):
    from tactile_common.lost_markers import fill_lost

    root, truth = lossy_folder
    out = tmp_path / 'lossy.h5'
    code = images_to_dataset.main(
        [
            '--images', str(root), '--labels', str(root / 'targets.csv'),
            '--reference', str(root / 'init.png'), '--out', str(out), '--quiet',
        ]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    data = load_dataset(out)
    written = [i for i in HIDDEN if len(HIDDEN[i]) <= 127 - 102]  # the default gate: 80 %
    assert len(data) == len(written) == 4 and 'tap_4.png: too_few_markers' in printed
    assert data.extra['n_filled'].tolist() == [len(HIDDEN[i]) for i in written]
    assert (data.extra['n_matched'] + data.extra['n_filled'] == 127).all()
    assert np.isfinite(data.displacement).all()
    reference = np.array(data.params['reference_positions'])  # the one it converted with
    for row, i in enumerate(written):
        values = data.displacement[row].astype(np.float64).reshape(-1, 2)
        lost = np.zeros(127, bool)
        lost[HIDDEN[i]] = True
        measured = np.where(lost[:, None], np.nan, values)
        # the same function as the tracker's, on the tap's measured markers
        np.testing.assert_allclose(values, fill_lost(measured, reference), atol=1e-4)
        # Near the truth: a pin under the ridge's crest moves most, which no neighbour shows, so
        # up to a third of its 15 px is missed there; at the rim, within a pixel.
        error = np.hypot(*(values - truth[i])[lost].T)
        assert (error < 0.35 * np.hypot(*truth[i][lost].T) + 1.0).all()
    report = json.loads((tmp_path / 'lossy.h5.report.json').read_text())
    assert report['min_matched'] == 102
    assert report['markers_filled']['taps'] == 3 and report['markers_filled']['values'] == 18
    assert 'lost markers filled from their neighbours: 18 values in 3 taps' in printed
