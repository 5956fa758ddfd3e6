"""The five aliasing properties of the paper, shown on a generated data set.

Position is measured in the work frame (apex x minus crest x, mm) and
orientation is the sensor yaw (deg), as the robot's labels are. The noise
level is that of taps that touch nothing.
"""

import numpy as np
from scipy.spatial import cKDTree

SHARP = [1, 2, 3, 4]
BLUNT = [5, 6, 7, 8, 9]


def norms(x):
    return np.linalg.norm(x, axis=1)


def wrap_deg(angle):
    """Orientation difference folded into [-90, 90): +90 and -90 are one ridge direction."""
    return (np.asarray(angle) + 90.0) % 180.0 - 90.0


def free_space_norms(sim, n=400):
    """Displacement norms of taps that touch nothing (19 mm beside the sharp edge): eq. (1)
    noise."""
    from sim_tactip.sim import TacTipSim

    with TacTipSim(seed=99) as noisy:
        taps, contact = noisy.tap_batch(1, np.full(n, 19.0), np.zeros(n))
    assert not contact.any()
    return norms(taps)


def leave_one_out_neighbour(x):
    tree = cKDTree(x)
    return tree.query(x, k=2)[1][:, 1]


def test_1_sharp_stimuli_tap_free_space_beyond_the_edge_blunt_ones_still_touch(paper_dataset):
    d = paper_dataset
    noise = free_space_norms(d)
    far = np.abs(d.position_mm) > 14.0
    sharp_far = np.isin(d.stimulus, SHARP) & far
    assert sharp_far.sum() > 150
    assert not d.contact[sharp_far].any()
    # Indistinguishable from noise: same norm distribution as taps in free air ...
    sharp_norms = norms(d.displacement[sharp_far])
    assert abs(np.median(sharp_norms) - np.median(noise)) < 0.05 * np.median(noise)
    assert sharp_norms.max() < noise.max() * 1.1
    # ... and no systematic pattern: their mean is as small as noise averages to.
    mean_norm = np.linalg.norm(d.displacement[sharp_far].mean(axis=0))
    assert mean_norm < 3 * np.median(noise) / np.sqrt(sharp_far.sum())
    # The sharpest edge is already free space beyond 12.5 mm.
    edge_far = (d.stimulus == 1) & (np.abs(d.position_mm) > 12.5)
    assert norms(d.displacement[edge_far]).max() < noise.max() * 1.1
    # Stimuli 5-9 still touch out there, clearly above the noise.
    for k in BLUNT:
        sel = (d.stimulus == k) & (np.abs(d.position_mm) > 12.0) & (np.abs(d.position_mm) < 14.0)
        touching = norms(d.displacement[sel])
        assert d.contact[sel].all(), k
        assert np.median(touching) > 2.5 * np.median(noise), k
        assert np.mean(touching > noise.max()) > 0.95, k
    # Within +/-10 mm every stimulus touches.
    near = np.abs(d.position_mm) < 10.0
    assert d.contact[near].all()
    assert norms(d.displacement[near]).min() > noise.max()


def test_2_flat_stimulus_gives_the_same_displacement_at_every_position(paper_dataset, exact_sim):
    d = paper_dataset
    flat = d.stimulus == 9
    x, p = d.displacement[flat], d.position_mm[flat]
    # Same orientation, different position: no more different than noise makes them.
    same_way = np.abs(wrap_deg(d.orientation_deg[flat])) < 5
    spread = norms(x[same_way] - x[same_way].mean(axis=0))
    noise = free_space_norms(d)
    assert np.median(spread) < 1.5 * np.median(noise)
    assert abs(np.corrcoef(p, norms(x))[0, 1]) < 0.15
    # A nearest-neighbour position estimate is no better than guessing.
    guess = p[leave_one_out_neighbour(x)]
    rms = np.sqrt(np.mean((guess - p) ** 2))
    assert rms > 0.8 * np.sqrt(2 * 30.0**2 / 12)
    for k in (5, 8):  # while curved stimuli locate well
        sel = (d.stimulus == k) & (np.abs(d.position_mm) < 10)
        guess_k = d.position_mm[sel][leave_one_out_neighbour(d.displacement[sel])]
        assert np.sqrt(np.mean((guess_k - d.position_mm[sel]) ** 2)) < 2.5
    # Noise-free: identical within 1 % of the signal out to +/-12 mm.
    positions = np.linspace(-12, 12, 25)
    exact, _ = exact_sim.tap_batch(9, positions, np.zeros_like(positions))
    assert norms(exact - exact[12]).max() < 0.01 * norms(exact[12:13])[0]


def test_3_orientation_of_the_flattest_stimuli_is_hard_to_tell(paper_dataset, exact_sim):
    d = paper_dataset
    errors = {}
    for k in range(1, 10):
        sel = (d.stimulus == k) & (np.abs(d.position_mm) < 5)
        o = d.orientation_deg[sel]
        guess = o[leave_one_out_neighbour(d.displacement[sel])]
        errors[k] = float(np.sqrt(np.mean(wrap_deg(guess - o) ** 2)))
    assert errors[9] > 40, errors  # flat: no orientation at all
    assert errors[8] > 1.2 * max(errors[k] for k in range(1, 6)), errors
    # Orientation signal per degree against the per-tap noise: a Cramer-Rao bound.
    sigma = 0.8 / np.sqrt(5)
    bound = {}
    for k in (3, 8, 9):
        a, _ = exact_sim.tap_batch(k, np.zeros(1), np.full(1, 10.0))
        b, _ = exact_sim.tap_batch(k, np.zeros(1), np.full(1, 12.0))
        slope = np.linalg.norm(b - a) / 2.0
        bound[k] = sigma / slope if slope > 0 else np.inf
    assert bound[9] == np.inf
    assert bound[8] > 3 * bound[3], bound


def test_4_orientation_wraps_round_minus_and_plus_90_deg_are_one_ridge(paper_dataset, exact_sim):
    """(p, +90 deg) and (-p, -90 deg) put the ridge in the same place in the sensor frame."""
    positions = np.linspace(-14, 14, 29)
    for k in (1, 4, 7):
        plus, _ = exact_sim.tap_batch(k, positions, np.full_like(positions, 90.0))
        minus_mirrored, _ = exact_sim.tap_batch(k, -positions, np.full_like(positions, -90.0))
        minus_same, _ = exact_sim.tap_batch(k, positions, np.full_like(positions, -90.0))
        np.testing.assert_allclose(plus, minus_mirrored, atol=1e-3)
        off_centre = (np.abs(positions) > 3) & (np.abs(positions) < 11)
        assert norms(plus - minus_same)[off_centre].min() > 5.0
    # Same on the pose path (PyBullet rays at the pose) ...
    config = exact_sim.config
    x4 = config.crest_x(4)
    exact_sim.set_pose(x4 + 0.005, 0.0, config.surface_z - 0.004, np.pi / 2)
    a = exact_sim.marker_positions()
    exact_sim.set_pose(x4 - 0.005, 0.0, config.surface_z - 0.004, -np.pi / 2)
    b = exact_sim.marker_positions()
    np.testing.assert_allclose(a, b, atol=1e-3)
    # ... and in the data: taps near +90 deg look like those near -90 deg at minus the position.
    d = paper_dataset
    for k in (3, 5, 7):
        up = (
            (d.stimulus == k)
            & (d.orientation_deg > 80)
            & (np.abs(d.position_mm) > 3)
            & (np.abs(d.position_mm) < 12)
        )
        down = (d.stimulus == k) & (d.orientation_deg < -80)
        nearest = cKDTree(d.displacement[down]).query(d.displacement[up])[1]
        matched = d.position_mm[down][nearest]
        assert np.median(np.abs(matched + d.position_mm[up])) < 1.5
        assert np.median(np.abs(matched - d.position_mm[up])) > 6.0


def test_5_the_sharpest_stimuli_are_hard_to_tell_apart_by_curvature(paper_dataset, exact_sim):
    d = paper_dataset

    def neighbour_accuracy(stimuli):
        sel = np.isin(d.stimulus, stimuli) & (np.abs(d.position_mm) < 5)
        s = d.stimulus[sel]
        return float(np.mean(s[leave_one_out_neighbour(d.displacement[sel])] == s))

    sharp, middle = neighbour_accuracy([1, 2, 3]), neighbour_accuracy([5, 6, 7])
    assert middle > 0.97 and sharp < middle - 0.1, (sharp, middle)
    # Noise-free: one LROC step changes the taps less among the sharp stimuli.
    positions = np.linspace(-5, 5, 11)
    zeros = np.zeros_like(positions)
    taps = {k: exact_sim.tap_batch(k, positions, zeros)[0] for k in range(1, 9)}
    step = {k: norms(taps[k + 1] - taps[k]).mean() for k in range(1, 8)}
    assert max(step[1], step[2]) < 0.6 * min(step[4], step[5]), step
