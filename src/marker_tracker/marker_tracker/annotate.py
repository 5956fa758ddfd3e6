"""Debug rendering: markers coloured by displacement, lost markers crossed out."""

from __future__ import annotations

import cv2
import numpy as np

LOST_COLOUR = (0, 0, 255)  # red (BGR)
DETECTION_COLOUR = (0, 255, 0)  # green


def annotate(
    gray: np.ndarray,
    positions: np.ndarray,
    tracked: np.ndarray | None = None,
    displacement: np.ndarray | None = None,
    full_scale_px: float = 10.0,
) -> np.ndarray:
    """A bgr8 copy of ``gray`` with each marker drawn.

    Tracked markers are circles coloured blue (still) to red (``full_scale_px``
    or more displaced) with a line from the reference position; untracked
    markers get a red cross at their last position. Without ``tracked`` every
    position is drawn as a plain green detection.
    """
    image = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if tracked is None:
        for x, y in positions:
            cv2.circle(image, (int(round(x)), int(round(y))), 5, DETECTION_COLOUR, 1, cv2.LINE_AA)
        return image
    if displacement is None:
        displacement = np.zeros_like(positions)
    displacement = np.asarray(displacement, dtype=np.float64).reshape(-1, 2)
    magnitude = np.hypot(*displacement.T)
    level = np.clip(magnitude / full_scale_px * 255.0, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(level.reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    for (x, y), (dx, dy), ok, colour in zip(
        positions, displacement, tracked, colours, strict=True
    ):
        centre = (int(round(x)), int(round(y)))
        if ok:
            colour = tuple(int(c) for c in colour)
            cv2.line(
                image, (int(round(x - dx)), int(round(y - dy))), centre, colour, 1, cv2.LINE_AA
            )
            cv2.circle(image, centre, 4, colour, -1, cv2.LINE_AA)
        else:
            cv2.drawMarker(image, centre, LOST_COLOUR, cv2.MARKER_TILTED_CROSS, 10, 2)
    return image
