"""Detection: sub-pixel accuracy, no assumed marker count, shape filters, ROI and mask."""

import cv2
import numpy as np
import pytest
from marker_tracker.detection import DetectionError, DetectorConfig, MarkerDetector
from marker_tracker.synthetic import dome_positions, realistic_frame
from scipy.optimize import linear_sum_assignment


def match_errors(found, truth):
    """Per-true-marker distance to its matched detection; inf where none within 3 px."""
    d = np.hypot(*(found[:, None, :] - truth[None, :, :]).transpose(2, 0, 1))
    rows, cols = linear_sum_assignment(d)
    errors = np.full(len(truth), np.inf)
    ok = d[rows, cols] < 3.0
    errors[cols[ok]] = d[rows, cols][ok]
    return errors, len(found) - ok.sum()


@pytest.mark.parametrize('downscale', [1, 2])
def test_sub_pixel_centres_on_a_noisy_blurred_frame(lattice, draw, downscale):
    rng = np.random.default_rng(3)
    truth = lattice + rng.uniform(-0.5, 0.5, lattice.shape)  # arbitrary sub-pixel phases
    found = MarkerDetector(DetectorConfig(downscale=downscale)).detect(
        draw(truth, blur_sigma=1.0, noise_sigma=3.0)
    )
    errors, spurious = match_errors(found, truth)
    assert np.isfinite(errors).all() and spurious == 0
    assert errors.mean() < 0.15
    assert errors.max() < 0.5


@pytest.mark.parametrize('downscale', [1, 2])
@pytest.mark.parametrize('n_markers', [37, 331])
def test_detects_any_marker_count(n_markers, draw, downscale):
    spacing = 30.0 if n_markers < 100 else 19.0
    truth = dome_positions(n_markers, (320.0, 240.0), spacing=spacing, dome_radius=260.0)
    found = MarkerDetector(DetectorConfig(downscale=downscale)).detect(
        draw(truth, radius=3.0 if n_markers > 100 else 4.0)
    )
    errors, spurious = match_errors(found, truth)
    assert len(found) == n_markers and spurious == 0 and np.isfinite(errors).all()


@pytest.mark.parametrize('downscale', [1, 2])
def test_realistic_frame_lighting_glare_and_dim_rim_markers(downscale):
    image, truth = realistic_frame(rng=np.random.default_rng(7))
    found = MarkerDetector(DetectorConfig(downscale=downscale)).detect(image)
    errors, spurious = match_errors(found, truth)
    assert np.isfinite(errors).all(), f'missed {np.isinf(errors).sum()} markers'
    assert spurious == 0
    assert errors.mean() < 0.2


def test_glare_arc_is_rejected_by_shape(lattice, draw):
    import cv2

    image = draw(lattice)
    cv2.ellipse(image, (320, 240), (225, 225), 0, -80, -10, 255, 3)
    found = MarkerDetector().detect(image)
    assert len(found) == len(lattice)


@pytest.mark.parametrize('downscale', [1, 2])
def test_compactness_alone_rejects_a_thick_glare_arc_at_any_downscale(lattice, draw, downscale):
    """With the elongation test switched off, min_fill must still reject a glare arc, whatever the
    downscale."""
    import cv2

    image = draw(lattice)
    cv2.ellipse(
        image, (320, 240), (60, 60), 0, 0, 120, 255, 9
    )  # a thick 120 deg arc, not very elongated
    found = MarkerDetector(
        DetectorConfig(downscale=downscale, max_aspect=100.0, max_area=100_000)
    ).detect(image)
    _, spurious = match_errors(found, lattice)
    assert spurious == 0


def test_dark_frame_gives_no_detections():
    assert MarkerDetector().detect(np.zeros((480, 640), np.uint8)).shape == (0, 2)
    assert MarkerDetector().detect(np.full((480, 640), 200, np.uint8)).shape == (0, 2)


@pytest.mark.parametrize('downscale', [1, 2])
def test_crop_and_mask_offsets_and_exclusion(lattice, draw, downscale):
    image = draw(lattice)
    crop = (160, 80, 320, 320)
    cropped = MarkerDetector(DetectorConfig(crop=crop, downscale=downscale)).detect(image)
    inside = (
        (lattice[:, 0] > 165)
        & (lattice[:, 0] < 475)
        & (lattice[:, 1] > 85)
        & (lattice[:, 1] < 395)
    )
    errors, _ = match_errors(cropped, lattice[inside])
    assert np.isfinite(errors).all() and errors.mean() < 0.15  # frame coordinates, not ROI ones
    masked = MarkerDetector(DetectorConfig(mask_radius=0.5, downscale=downscale)).detect(
        image
    )  # radius 120 px
    radius = np.hypot(*(masked - (319.5, 239.5)).T)
    assert len(masked) > 20 and radius.max() < 120
    assert len(masked) < len(lattice)


def test_inverted_dark_markers(lattice, draw):
    image = 255 - draw(lattice)
    found = MarkerDetector(DetectorConfig(invert=True)).detect(image)
    assert np.isfinite(match_errors(found, lattice)[0]).all()


@pytest.mark.parametrize(
    'bad',
    [
        np.zeros((4, 4, 3), np.uint8),
        np.zeros((10, 10), np.float32),
        np.zeros((2, 2), np.uint8),
        'image',
    ],
)
def test_bad_input_raises_detection_error(bad):
    with pytest.raises(DetectionError):
        MarkerDetector().detect(bad)


def test_crop_outside_frame_is_a_detection_error():
    with pytest.raises(DetectionError, match='does not fit'):
        MarkerDetector(DetectorConfig(crop=(600, 0, 100, 100))).detect(
            np.zeros((480, 640), np.uint8)
        )


@pytest.mark.parametrize(
    'change',
    [
        dict(block_size=30),
        dict(threshold=0),
        dict(min_area=10, max_area=5),
        dict(min_fill=1.5),
        dict(max_aspect=0.5),
        dict(crop=(0, 0, 0, 10)),
        dict(mask_radius=-1),
        dict(downscale=3),
        dict(nonsense=1),
    ],
)
def test_invalid_config_is_refused(change):
    with pytest.raises(ValueError):
        DetectorConfig().updated(**change)


def test_the_mask_keeps_or_drops_whole_blobs(lattice, draw):
    """Bright housing edges that the mask circle crosses are judged whole (not markers)
    instead of being cut into marker-sized pieces at the circle."""
    image = draw(lattice)
    for angle in np.deg2rad([30, 100, 200, 290]):  # radial bars from 5 px inside the circle
        u = np.array([np.cos(angle), np.sin(angle)])
        start, end = (np.array([320, 240]) + r * u for r in (216, 240))
        cv2.line(image, tuple(int(v) for v in start), tuple(int(v) for v in end), 200, 4)
    config = DetectorConfig(mask_radius=0.92, downscale=1)  # radius 221 px
    found = MarkerDetector(config).detect(image)
    errors, _ = match_errors(found, lattice)
    assert len(found) == len(lattice) and np.isfinite(errors).all()
    circle = np.zeros_like(image)
    cv2.circle(circle, (320, 240), 221, 255, -1)
    cut = MarkerDetector(DetectorConfig(downscale=1)).detect(cv2.bitwise_and(image, circle))
    assert len(cut) > len(lattice)  # masking pixels first leaves the bars' ends as blobs
