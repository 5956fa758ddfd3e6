"""Synthetic TacTip-like frames for the driver tests (a plain module: conftest names collide across
packages)."""

import cv2
import numpy as np

SIZE = (480, 640)


def synthetic_frame(index: int) -> np.ndarray:
    """A mono frame whose index survives lossy (MJPG) coding: the mean level is 40 + 6 * index."""
    frame = np.full(SIZE, 40 + 6 * index, np.uint8)
    for row in range(6):
        for col in range(8):
            cv2.circle(
                frame, (40 + col * 80, 40 + row * 80), 9, 255 if (row + col + index) % 2 else 0, -1
            )
    frame[:] = np.clip(frame.astype(np.int16) - frame.mean() + 40 + 6 * index, 0, 255).astype(
        np.uint8
    )
    return frame


def frame_index(image: np.ndarray) -> int:
    return int(round((float(image.mean()) - 40) / 6))
