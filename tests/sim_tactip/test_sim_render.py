"""The camera renderer: format, the look of a TacTip frame, ground truth on the blobs."""

import cv2
import numpy as np
import pytest
from sim_tactip.sim import TacTipSim


@pytest.fixture(scope='module')
def sim():
    with TacTipSim(seed=3) as s:
        yield s


def blob_centroids(image, threshold=120):
    _, binary = cv2.threshold(image, threshold, 255, cv2.THRESH_BINARY)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(binary)
    return labels, centroids[1:], stats[1:]


@pytest.mark.parametrize(
    'pose', [(0.0, 0.0, 0.030, 0.0), (0.002, 0.0, 0.006, 0.6), (0.150, 0.01, 0.0055, -1.2)]
)
def test_ground_truth_markers_lie_on_bright_blobs(sim, pose):
    sim.set_pose(*pose)
    truth = sim.marker_positions()
    image = sim.render(truth)
    assert image.shape == (480, 640) and image.dtype == np.uint8
    labels, centroids, stats = blob_centroids(image)
    hit = labels[np.round(truth[:, 1]).astype(int), np.round(truth[:, 0]).astype(int)]
    assert np.all(hit > 0), 'every true marker centre is on a blob'
    assert len(set(hit.tolist())) == len(truth), 'one blob per marker'
    error = np.linalg.norm(centroids[hit - 1] - truth, axis=1)
    assert np.median(error) < 0.3 and error.max() < 1.0, error.max()


def test_frame_looks_like_the_sensor(sim):
    sim.set_pose(0.0, 0.0, 0.030, 0.0)
    image = sim.render().astype(float)
    v, u = np.mgrid[0:480, 0:640]
    r = np.hypot(u - 320, v - 240)
    outside, gel = image[r > 245], image[(r < 230) & (r > 215)]
    assert outside.mean() < 15, 'dark outside the aperture'
    assert 30 < np.median(gel) < 90, 'dim gel inside'
    centre_gel = image[(r > 8) & (r < 14)]
    assert np.median(gel) > np.median(centre_gel) + 10, 'uneven lighting: brighter rim'
    assert image.max() > 180, 'bright pins'
    # Sensor noise: two frames of the same markers differ, but only by a few grey levels.
    positions = sim.reference_positions()
    a, b = sim.render(positions).astype(float), sim.render(positions).astype(float)
    assert 1.0 < np.std(a - b) < 8.0
    # Blur: pin edges are ramps, not steps.
    row = a[int(round(positions[0, 1]))]
    centre = int(round(positions[0, 0]))
    profile = row[centre - 10 : centre + 11]
    assert np.sum((profile > profile.min() + 20) & (profile < profile.max() - 20)) >= 2


def test_render_refuses_wrong_shapes(sim):
    with pytest.raises(ValueError, match=r'\(127, 2\)'):
        sim.render(np.zeros((10, 2)))


def test_markers_off_the_image_are_skipped(sim):
    positions = sim.reference_positions()
    positions[5] = [-50.0, 900.0]
    positions[6] = [np.nan, np.nan]
    assert sim.render(positions).shape == (480, 640)
