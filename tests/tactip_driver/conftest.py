"""Video file and image folder fixtures for the driver tests."""

import cv2
import numpy as np
import pytest
from driver_helpers import SIZE, synthetic_frame


@pytest.fixture(scope='session')
def video_file(tmp_path_factory):
    """30 frames at 20 frames/s, MJPG in .avi, written by OpenCV."""
    path = tmp_path_factory.mktemp('video') / 'tap.avi'
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'MJPG'), 20.0, SIZE[::-1])
    assert writer.isOpened()
    for index in range(30):
        writer.write(cv2.cvtColor(synthetic_frame(index), cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


@pytest.fixture
def image_folder(tmp_path):
    """12 PNG frames (frame_000.png ...), one of them colour."""
    for index in range(12):
        image = synthetic_frame(index)
        if index == 3:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        cv2.imwrite(str(tmp_path / f'frame_{index:03d}.png'), image)
    return tmp_path


@pytest.fixture(scope='session')
def sim_video(tmp_path_factory):
    """Frames of the simulated TacTip pressing into stimulus 5, MJPG at 30 frames/s, and the
    originals."""
    from sim_tactip.sim import TacTipSim

    sim = TacTipSim(seed=0)
    frames = []
    for depth in np.linspace(0.0, 0.004, 8):
        sim.set_pose(0.002, 0.0, 0.010 - depth + 0.0005, 0.2)
        frames.append(sim.render())
    path = tmp_path_factory.mktemp('sim_video') / 'sim.avi'
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter_fourcc(*'MJPG'), 30.0, (frames[0].shape[1], frames[0].shape[0])
    )
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path, frames
