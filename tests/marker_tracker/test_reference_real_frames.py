"""Frames like real TacTips' (squeezed or spreading domes, 2-4 px pins, 0/255, housing arcs,
border blobs, either polarity, 128x128 to 640x480, tap frames): --suggest finds exactly N and
the count itself, the reference is accepted; no lattice is refused."""

import cv2
import numpy as np
import pytest
from marker_tracker.detect_cli import main
from marker_tracker.detection import DetectorConfig, MarkerDetector
from marker_tracker.suggest import SuggestError, suggest_config, suggest_detector
from marker_tracker.synthetic import (
    NEGATIVE_KINDS,
    negative_frame,
    sensor_frame,
    varied_sensor_frame,
)
from marker_tracker.tracking import MarkerTracker
from scipy.spatial import cKDTree


def grey(image):
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def tracker_accepts(n, frames, config):
    detector, tracker = MarkerDetector(config), MarkerTracker(n, reference_frames=len(frames))
    results = [tracker.update(detector.detect(grey(frame))) for frame in frames]
    return results[-1]


def assert_on_the_true_pins(markers, truth):
    tree = cKDTree(truth)
    spacing = tree.query(truth, k=2)[0][:, 1]
    distance, index = tree.query(markers)
    assert len(set(index.tolist())) == len(truth)
    assert (distance < 0.3 * spacing[index]).all()


CASES = [
    (n, kind, dark, rim)
    for n in (127, 331)
    for kind, dark, rim in [
        ('colour', False, None),
        ('colour', True, 'clipped'),
        ('grey', True, None),
        ('grey', False, 'clipped'),
        ('binary', False, None),
        ('binary', True, None),
        ('binary', False, 'clipped'),
    ]
]


@pytest.mark.parametrize('n,kind,dark,rim', CASES)
def test_realistic_frames_give_exactly_n_and_an_accepted_reference(n, kind, dark, rim):
    seed = 11 + n
    image, truth = sensor_frame(n, kind, np.random.default_rng(seed), dark, rim)
    assert image.ndim == (3 if kind == 'colour' else 2)
    found = suggest_config(image, n)
    assert found.found == n and found.config.invert == dark
    assert ('dark pins' if dark else 'bright pins') in found.polarity
    assert_on_the_true_pins(found.markers, truth)
    again, _ = sensor_frame(
        n, kind, np.random.default_rng(seed), dark, rim, np.random.default_rng(1)
    )
    assert not np.array_equal(grey(again), grey(image))  # new pixel noise, the same sensor
    result = tracker_accepts(n, [image, again], found.config)
    assert result.state == 'tracking', result.message
    assert_on_the_true_pins(result.positions, truth)


@pytest.mark.parametrize(
    'n,kind,dark,angle',
    [
        (127, 'binary', False, 1.4),
        (127, 'colour', True, 1.4),
        (127, 'grey', False, 1.3),
        (331, 'colour', False, 1.3),
        (331, 'binary', True, 1.2),
    ],
)
def test_frames_of_a_dome_squeezed_like_the_real_127_pin_tactip_are_accepted(n, kind, dark, angle):
    """The real 127-pin sensor's rim sits about 1.4 rad round its dome (radial spacing 0.17 of
    the centre's), where the reference was refused ("ring 5 has 29 markers")."""
    image, truth = sensor_frame(n, kind, np.random.default_rng(1), dark, angle=angle)
    found = suggest_config(image, n)
    assert found.found == n and found.config.invert == dark
    assert_on_the_true_pins(found.markers, truth)
    again, _ = sensor_frame(
        n, kind, np.random.default_rng(1), dark, None, np.random.default_rng(2), angle
    )
    result = tracker_accepts(n, [image, again], found.config)
    assert result.state == 'tracking', result.message
    assert_on_the_true_pins(result.positions, truth)


def test_the_rim_is_squeezed_as_a_real_dome_squeezes_it():
    """The frames mean something: the outer rings' spacing is well under the centre's, so a
    nearest-neighbour link rule (1.4 x the local spacing) no longer links round the rim."""
    _, truth = sensor_frame(127, 'binary', np.random.default_rng(3))
    spacing = cKDTree(truth).query(truth, k=2)[0][:, 1]
    centre, rim = np.median(spacing[:7]), np.median(spacing[91:])
    assert rim < 0.8 * centre
    image, _ = sensor_frame(127, 'binary', np.random.default_rng(3))
    assert set(np.unique(image)) == {0, 255}
    _, areas = MarkerDetector(
        DetectorConfig(blur_sigma=0, downscale=1, min_area=1)
    ).detect_with_areas(image)
    assert 6 <= np.median(areas) <= 16  # pins of 3-4 px


def test_the_cli_suggests_from_colour_and_thresholded_files(tmp_path, capsys):
    for n, kind in [(331, 'colour'), (127, 'binary')]:
        image, truth = sensor_frame(n, kind, np.random.default_rng(5))
        path, config = tmp_path / f'{kind}.png', tmp_path / f'{kind}.yaml'
        cv2.imwrite(str(path), image)
        assert (
            main([str(path), '--markers', str(n), '--suggest', '--write-config', str(config)]) == 0
        )
        assert f'{n} of {n} markers found' in capsys.readouterr().out
        assert main([str(path), '--markers', str(n), '--detector', str(config)]) == 0


def test_a_rim_pin_merged_with_the_housing_is_refused_with_the_rule():
    """One pin joined to a housing arc is no compact blob: N - 1 pins, and a reference needs
    every pin, so the frame is refused (take another frame, or mask the arc) rather than
    guessed."""
    image, _ = sensor_frame(127, 'binary', np.random.default_rng(2), rim_pin='merged')
    with pytest.raises(SuggestError, match='every marker in view as a blob of its own'):
        suggest_config(image, 127)
    detections = MarkerDetector(DetectorConfig(blur_sigma=0, downscale=1)).detect(image)
    result = MarkerTracker(127).update(detections)
    assert result.state == 'waiting'


@pytest.mark.parametrize('kind', NEGATIVE_KINDS)
@pytest.mark.parametrize('binary', [False, True])
def test_frames_without_a_lattice_are_refused(kind, binary):
    """One seed each here; benchmarks/detection_real_frames.py refuses 224 of 224."""
    image = negative_frame(kind, 127, np.random.default_rng(int(binary)), binary)
    with pytest.raises(SuggestError, match='no threshold gives a 127-marker lattice'):
        suggest_config(image, 127)
    with pytest.raises(SuggestError, match='no threshold gives a pin lattice'):
        suggest_detector(image)  # nor any count
    for threshold in (8.0, 32.0, 96.0):
        config = DetectorConfig(threshold=threshold, downscale=1, min_area=2)
        assert tracker_accepts(127, [image], config).state == 'waiting'


def test_a_blob_field_of_exactly_n_pin_like_blobs_is_refused():
    """As many blobs as pins, of the pins' size, packed as densely: the count alone would
    accept it."""
    image = negative_frame('packed blob field', 127, np.random.default_rng(0), binary=True)
    blobs = MarkerDetector(DetectorConfig(blur_sigma=0, downscale=1, min_area=1)).detect(image)
    assert len(blobs) == 127
    result = MarkerTracker(127).update(blobs)
    assert result.state == 'waiting' and 'lattice' in result.message


def issue_22_frame(seed, noise_seed=None):
    """Like the no-contact frame of issue 22: 256x256 0/255, 127 pins spreading towards the
    rim (nearest-neighbour spacing about 1.8x, pin area about 3.5x the centre's), six
    housing arcs, a compact blob in a corner and a small one at the left edge."""
    noise = None if noise_seed is None else np.random.default_rng(noise_seed)
    return sensor_frame(
        127,
        'binary',
        np.random.default_rng(seed),
        noise_rng=noise,
        spread=1.73,
        pin_growth=3.5,
        arcs=6,
        border_blobs=True,
    )


@pytest.mark.parametrize('seed', [0, 1])
def test_the_issue_22_frame_is_counted_and_accepted_without_being_told_the_count(seed):
    image, truth = issue_22_frame(seed)
    spacing = cKDTree(truth).query(truth, k=2)[0][:, 1]
    by_radius = np.argsort(np.hypot(*(truth - truth[0]).T))
    assert np.median(spacing[by_radius[-20:]]) > 1.6 * np.median(spacing[by_radius[:20]])
    _, areas = MarkerDetector(
        DetectorConfig(blur_sigma=0, downscale=1, min_area=1, max_area=5000)
    ).detect_with_areas(image)
    assert areas.max() > 80  # the corner blob (the arcs are no compact blobs)
    found = suggest_detector(image)  # the count is not given
    assert found.count_found and found.n_markers == 127 and found.found == 127
    assert not found.config.invert and found.spacing_px > 0
    assert any(line.startswith('count: 127 pins found') for line in found.lines)
    assert any('spreading' in line for line in found.lines)
    assert_on_the_true_pins(found.markers, truth)
    again, _ = issue_22_frame(seed, noise_seed=9)
    result = tracker_accepts(127, [image, again], found.config)
    assert result.state == 'tracking', result.message


def test_the_cli_finds_the_count_and_says_what_it_decided(tmp_path, capsys):
    image, _ = issue_22_frame(0)
    path, config = tmp_path / 'init.png', tmp_path / 'cfg.yaml'
    cv2.imwrite(str(path), image)
    assert main([str(path), '--suggest', '--markers', 'auto', '--write-config', str(config)]) == 0
    printed = capsys.readouterr()
    assert '127 of 127 markers found (found)' in printed.out
    assert 'count: 127 pins found' in printed.err and 'polarity: bright pins' in printed.err
    assert main([str(path), '--markers', '127', '--detector', str(config)]) == 0
    assert main([str(path), '--markers', 'auto']) == 2  # a count needs --suggest to find it


@pytest.mark.parametrize('seed', [0, 1])
def test_331_pins_of_2_to_3_px_in_a_128x128_thresholded_frame_are_counted(seed):
    """The public data sets' frames: 128x128, 331 pins of 5-8 px^2 about 4.5-5 px apart,
    where a 31 px local-mean window spans six spacings."""
    image, truth = sensor_frame(
        331, 'binary', np.random.default_rng(seed), angle=0.35, size=(128, 128), pin_growth=1.6
    )
    assert 4.2 < np.median(cKDTree(truth).query(truth, k=2)[0][:, 1]) < 5.2
    found = suggest_detector(image)
    assert found.n_markers == 331 and found.found == 331
    assert found.config.block_size < 12  # scaled with the pins, not the 31 px default
    assert_on_the_true_pins(found.markers, truth)


@pytest.mark.parametrize('seed', range(4))
def test_varied_frames_are_counted_and_accepted(seed):
    """One seed draws the count, kind, size (128x128-640x480), profile direction and
    strength, pin size law, polarity, arcs and border blobs; the benchmark sweeps 100s."""
    image, truth, drawn = varied_sensor_frame(np.random.default_rng(100 + seed))
    found = suggest_detector(image)
    assert (found.n_markers, found.found) == (drawn['n'], drawn['n']), drawn
    assert found.config.invert == drawn['dark']
    assert_on_the_true_pins(found.markers, truth)


def test_a_tap_frame_gives_the_detector_too():
    """A folder with no no-contact frame: the pins of a tap frame are pushed out from the
    contact (0.25 spacings here), and the lattice is still found and counted."""
    image, truth = sensor_frame(
        127, 'grey', np.random.default_rng(4), spread=1.4, pin_growth=2.0, tap=0.25
    )
    rest, _ = sensor_frame(127, 'grey', np.random.default_rng(4), spread=1.4, pin_growth=2.0)
    assert np.abs(grey(image).astype(int) - grey(rest)).max() > 100  # the pins moved
    found = suggest_detector(image)
    assert found.n_markers == 127 and found.found == 127
    assert_on_the_true_pins(found.markers, truth)
