"""Debug rendering: colour by displacement, lost markers crossed in red."""

import numpy as np
from marker_tracker.annotate import LOST_COLOUR, annotate


def test_tracked_coloured_by_displacement_and_lost_crossed():
    gray = np.zeros((60, 90), np.uint8)
    positions = np.array([[15.0, 30.0], [45.0, 30.0], [75.0, 30.0]])
    displacement = np.array([[0.0, 0.0], [20.0, 0.0], [0.0, 0.0]])
    image = annotate(
        gray, positions, np.array([True, True, False]), displacement, full_scale_px=10.0
    )
    assert image.shape == (60, 90, 3) and image.dtype == np.uint8
    still, moved, lost = image[30, 15], image[30, 45], image[30, 75]
    assert still[0] > still[2]  # blue end of the scale: not displaced
    assert moved[2] > moved[0]  # red end: displaced by full scale or more
    assert tuple(lost) == LOST_COLOUR  # cross drawn through the last position
    assert image[30, 30].any()  # the line from the reference position (35, 30) to (45, 30)


def test_plain_detections():
    image = annotate(np.zeros((20, 20), np.uint8), np.array([[10.0, 10.0]]))
    assert (
        image[10, 15, 1] > 150 and image[10, 15, 0] == 0 and image[10, 10].sum() == 0
    )  # green ring, hollow
