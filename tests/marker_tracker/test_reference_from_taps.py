"""images_to_dataset with no no-contact frame: the reference built from the taps themselves,
the rule that finds a no-contact frame, a training set's reference reused, and determinism."""

import csv
import json
import shutil

import cv2
import numpy as np
import pytest
from marker_tracker.ordering import rings_for
from marker_tracker.tap_reference import TapReferenceError, reference_from_taps, sample_indices
from tactile_common.dataset import load_dataset

from marker_tracker import images_to_dataset, synthetic

sim_module = pytest.importorskip('sim_tactip.sim', reason='sim_tactip is not built')

TAPS = 12


@pytest.fixture(scope='module')
def taps_folder(tmp_path_factory):
    """Tap frames only (every frame a tap at 3-5 mm, stimulus 5) and targets.csv; the true rest
    frame is written outside the folder; the true displacement of every tap."""
    base = tmp_path_factory.mktemp('taps')
    root = base / 'folder'
    root.mkdir()
    rng = np.random.default_rng(7)
    with sim_module.TacTipSim(seed=7, noise=sim_module.NoiseModel(frames=1)) as sim:
        rest = sim.reference_positions()
        cv2.imwrite(str(base / 'rest.png'), sim.render(rest))
        truth, rows = [], []
        for i in range(TAPS):
            position, orientation = rng.uniform(-12, 12), rng.uniform(-45, 45)
            depth = rng.uniform(3, 5)
            displacement, _ = sim.tap_batch(5, [position], [orientation], depth)
            truth.append(displacement.reshape(-1, 2))
            cv2.imwrite(str(root / f'tap_{i:03d}.png'), sim.render(rest + truth[-1]))
            rows.append([f'tap_{i:03d}.png', 0.0, position, depth, 0.0, 0.0, orientation])
    with open(root / 'targets.csv', 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['image_name', *[f'pose_{k}' for k in range(1, 7)]])
        writer.writerows(rows)
    return root, base / 'rest.png', rest, np.array(truth)


def convert(root, out, *extra):
    return images_to_dataset.main(
        [
            '--images', str(root), '--labels', str(root / 'targets.csv'),
            '--map', 'position_mm=pose_2', '--map', 'orientation_deg=pose_6',
            '--out', str(out), '--quiet', *extra,
        ]
    )  # fmt: skip


def test_with_no_reference_it_builds_one_from_the_taps_and_says_so(taps_folder, tmp_path, capsys):
    root, _, rest, truth = taps_folder
    out = tmp_path / 'taps.h5'
    assert convert(root, out) == 0
    printed = capsys.readouterr().out
    assert 'reference: no no-contact frame given or found' in printed
    assert f'built from {TAPS} of {TAPS} sampled taps' in printed
    assert (
        'markers: 127 (counted in tap_' in printed and 'detector: suggested from tap_' in printed
    )
    report = json.loads((tmp_path / 'taps.h5.report.json').read_text())
    assert report['decisions']['reference']['source'] == 'taps'
    assert report['decisions']['reference']['taps_used'] == TAPS
    assert report['taps_written'] == TAPS
    data = load_dataset(out)
    assert data.params['reference_source']['source'] == 'taps'
    reference = np.array(data.params['reference_positions'])
    # Index for index the true pins (the canonical order of a no-contact frame): each is
    # nearest to its own rest position, off it by the median of its tap displacements.
    nearest = np.argmin(np.hypot(*(reference[:, None] - rest[None]).transpose(2, 0, 1)), axis=1)
    assert (nearest == np.arange(127)).all()
    offset = reference - rest
    np.testing.assert_allclose(offset, np.median(truth, axis=0), atol=1.5)
    # Displacements are the true ones minus that fixed offset, per marker.
    error = data.displacement.reshape(TAPS, 127, 2) - (truth - offset)
    assert np.abs(error).mean() < 0.3 and np.abs(error).max() < 2.5


def test_the_same_command_on_the_same_folder_gives_the_same_set(taps_folder, tmp_path):
    root = taps_folder[0]
    assert convert(root, tmp_path / 'a.h5') == 0
    assert convert(root, tmp_path / 'b.h5') == 0
    a, b = load_dataset(tmp_path / 'a.h5'), load_dataset(tmp_path / 'b.h5')
    np.testing.assert_array_equal(a.displacement, b.displacement)
    assert a.attrs['params_json'] == b.attrs['params_json']


def test_a_test_folder_reuses_the_training_sets_reference(taps_folder, tmp_path, capsys):
    root = taps_folder[0]
    assert convert(root, tmp_path / 'train.h5') == 0
    test = tmp_path / 'test'
    test.mkdir()
    for i in range(0, TAPS, 3):
        shutil.copy(root / f'tap_{i:03d}.png', test)
    lines = (root / 'targets.csv').read_text().splitlines()
    (test / 'targets.csv').write_text('\n'.join([lines[0], *lines[1::3]]) + '\n')
    capsys.readouterr()
    assert convert(test, tmp_path / 'test.h5', '--reference', str(tmp_path / 'train.h5')) == 0
    assert f'reference: set (reused from {tmp_path / "train.h5"})' in capsys.readouterr().out
    train, held = load_dataset(tmp_path / 'train.h5'), load_dataset(tmp_path / 'test.h5')
    assert train.params['reference_positions'] == held.params['reference_positions']
    assert train.params['detector'] == held.params['detector']
    np.testing.assert_array_equal(held.displacement, train.displacement[::3])


def test_a_no_contact_frame_is_found_by_its_name_unless_taps_are_asked_for(
    taps_folder, tmp_path, capsys
):
    root, rest_png, rest, _ = taps_folder
    folder = tmp_path / 'with_init'
    shutil.copytree(root, folder)
    shutil.copy(rest_png, folder / 'init.png')
    assert convert(folder, tmp_path / 'found.h5') == 0
    assert 'reference: found (named init.png)' in capsys.readouterr().out
    reference = np.array(load_dataset(tmp_path / 'found.h5').params['reference_positions'])
    assert np.hypot(*(reference - rest).T).max() < 1.0
    assert convert(folder, tmp_path / 'taps.h5', '--reference-from-taps') == 0
    assert 'reference: given --reference-from-taps: built from' in capsys.readouterr().out


def test_rows_the_table_marks_as_no_contact_are_the_reference(taps_folder, tmp_path, capsys):
    root, rest_png, rest, _ = taps_folder
    folder = tmp_path / 'marked'
    shutil.copytree(root, folder)
    shutil.copy(rest_png, folder / 'frame_rest.png')
    lines = (folder / 'targets.csv').read_text().splitlines()
    rows = [lines[0] + ',touch', *[line + ',1' for line in lines[1:]], 'frame_rest.png' + ',0' * 7]
    (folder / 'targets.csv').write_text('\n'.join(rows) + '\n')
    assert convert(folder, tmp_path / 'marked.h5', '--map', 'contact=touch') == 0
    assert 'table rows with touch = 0: frame_rest.png' in capsys.readouterr().out
    reference = np.array(load_dataset(tmp_path / 'marked.h5').params['reference_positions'])
    assert np.hypot(*(reference - rest).T).max() < 1.0


@pytest.mark.parametrize(
    'extra,message',
    [
        ([], 'cannot count the pins: none of the 3 frames tried'),
        (['--markers', '127'], 'no reference from the taps: none of the 3 sampled taps'),
    ],
)
def test_taps_that_never_show_the_lattice_are_refused_with_the_reason(
    tmp_path, capsys, extra, message
):
    for i in range(3):  # a blank gel: no pins at all
        cv2.imwrite(str(tmp_path / f'n{i}.png'), np.full((120, 160), 40 + i, np.uint8))
    (tmp_path / 'targets.csv').write_text('image_name\nn0.png\nn1.png\nn2.png\n')
    code = images_to_dataset.main(
        [
            '--images', str(tmp_path), '--labels', str(tmp_path / 'targets.csv'),
            '--out', str(tmp_path / 'x.h5'), '--quiet', *extra,
        ]
    )  # fmt: skip
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / 'x.h5').exists()


def test_sample_indices_are_spread_sorted_and_include_both_ends():
    assert sample_indices(5, 10) == [0, 1, 2, 3, 4]
    picked = sample_indices(1000, 7)
    assert picked == sorted(picked) and picked[0] == 0 and picked[-1] == 999 and len(picked) == 7


def test_too_few_detections_give_no_reference():
    with pytest.raises(TapReferenceError, match='none of the 1 sampled taps'):
        reference_from_taps([('a', np.zeros((5, 2)))], 127)


def test_a_folder_of_small_thresholded_331_pin_taps_converts_with_no_configuration(tmp_path):
    """The issue's public sets: 128x128 frames thresholded to 0/255, 331 pins of 2-3 px, every
    frame a tap, no pin count given."""
    size, n = 128, 331
    rng = np.random.default_rng(3)
    centre, outer = np.array([size / 2.0, size / 2.0]), 0.38 * size
    dome = 1.6 * outer  # as synthetic.binary_frame draws its dome
    spacing = dome * np.arcsin(outer / dome) / rings_for(n)
    rest = synthetic.dome_positions(n, centre, spacing, dome_radius=dome)
    truth, rows = [], []
    for i in range(12):  # a contact pushes the pins out from where it presses
        away = rest - (centre + rng.uniform(-0.3, 0.3, 2) * outer)
        width = rng.uniform(3.0, 6.0) * spacing
        push = np.exp(0.5 - (away**2).sum(axis=1) / (2.0 * width**2)) / width
        truth.append(rng.uniform(0.3, 0.5) * spacing * push[:, None] * away)
        image, _ = synthetic.binary_frame(n, size, rng=rng, positions=rest + truth[-1])
        cv2.imwrite(str(tmp_path / f't{i:02d}.png'), image)
        rows.append(f't{i:02d}.png,{i}\n')
    (tmp_path / 'targets.csv').write_text('image_name,pose_2\n' + ''.join(rows))
    out = tmp_path / 'small.h5'
    code = images_to_dataset.main(
        [
            '--images', str(tmp_path), '--labels', str(tmp_path / 'targets.csv'),
            '--map', 'position_mm=pose_2', '--out', str(out), '--quiet',
        ]
    )  # fmt: skip
    assert code == 0
    data = load_dataset(out)
    assert data.n_markers == 331 and len(data) == 12 and (data.extra['n_matched'] == 331).all()
    reference = np.array(data.params['reference_positions'])
    nearest = np.argmin(np.hypot(*(reference[:, None] - rest[None]).transpose(2, 0, 1)), axis=1)
    assert (nearest == np.arange(n)).all()
    error = data.displacement.reshape(12, n, 2) - (np.array(truth) - (reference - rest))
    assert np.abs(error).mean() < 0.25  # px, pins of 2-3 px thresholded


def test_a_set_not_written_by_this_tool_is_refused_as_a_reference(taps_folder, tmp_path, capsys):
    from tactile_common.dataset import DatasetWriter

    other = tmp_path / 'sim.h5'
    with DatasetWriter(str(other), n_markers=127, attrs={'source': 'sim'}) as writer:
        zeros = np.zeros(1)
        writer.append(np.zeros((1, 254)), zeros, zeros, zeros, np.ones(1, np.int16), zeros > 0)
        writer.finish()
    assert convert(taps_folder[0], tmp_path / 'x.h5', '--reference', str(other)) == 2
    assert 'no reference_positions in its parameters' in capsys.readouterr().err
