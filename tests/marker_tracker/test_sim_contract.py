"""Contract with sim_tactip: the tracker's canonical order is the simulation's marker order."""

import numpy as np
import pytest
from marker_tracker.detection import MarkerDetector
from marker_tracker.tracking import MarkerTracker

sim_module = pytest.importorskip(
    'sim_tactip.sim', reason='sim_tactip is not built in this workspace'
)


def test_reference_from_rendered_frames_matches_sim_order_and_positions():
    sim = sim_module.TacTipSim(seed=3)
    detector = MarkerDetector()
    tracker = MarkerTracker(sim.n_markers, reference_frames=3)
    for _ in range(3):
        result = tracker.update(detector.detect(sim.render(sim.reference_positions())))
    assert result.state == 'tracking'
    np.testing.assert_allclose(tracker.reference, sim.reference_positions(), atol=0.3)
    for depth_mm in (
        1.0,
        2.0,
        3.0,
        4.0,
    ):  # a press into stimulus 5, frame by frame (shared scene contract)
        sim.set_pose(0.0, 0.0, 0.010 - depth_mm * 1e-3, 0.5)
        truth = sim.marker_positions()
        result = tracker.update(detector.detect(sim.render(truth)))
    assert result.n_tracked == sim.n_markers
    np.testing.assert_allclose(result.positions, truth, atol=0.5)
    assert np.abs(result.displacement).max() > 3.0  # the press really moved the markers
