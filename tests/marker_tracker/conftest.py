"""Synthetic TacTip frames shared by the marker_tracker tests."""

import numpy as np
import pytest
from marker_tracker.synthetic import dome_positions, render


@pytest.fixture
def lattice():
    """127 pin centres on a dome, canonical order, 640x480 frame coordinates."""
    return dome_positions(127, centre=(320.0, 240.0), spacing=30.0, dome_radius=200.0)


@pytest.fixture
def draw():
    """draw(positions, seed=0, **render_kwargs) -> mono8 frame."""

    def _draw(positions, seed=0, **kwargs):
        return render(positions, rng=np.random.default_rng(seed), **kwargs)

    return _draw
