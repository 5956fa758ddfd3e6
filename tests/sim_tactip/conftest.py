"""Shared fixtures: one generated data set (the paper's protocol) and a noise-free sim."""

import os

import pytest
from sim_tactip.generate_dataset import main as generate
from sim_tactip.sim import NoiseModel, TacTipSim
from tactile_common.dataset import load_dataset


@pytest.fixture(scope='session')
def paper_dataset(tmp_path_factory):
    """9 stimuli x 1000 taps, +/-15 mm, +/-90 deg, 4 mm deep: a training set.

    Seed 1 unless SIM_TEST_SEED says otherwise (to check the margins on other draws).
    """
    path = tmp_path_factory.mktemp('sim_data') / 'train.h5'
    seed = os.environ.get('SIM_TEST_SEED', '1')
    assert (
        generate(
            [
                '--stimuli',
                '1-9',
                '--taps-per-stimulus',
                '1000',
                '--seed',
                seed,
                '--out',
                str(path),
                '--quiet',
            ]
        )
        == 0
    )
    return load_dataset(path)


@pytest.fixture(scope='session')
def exact_sim():
    """A simulation without eq. (1) noise, for the noise-free sensor function g(y)."""
    sim = TacTipSim(seed=0, noise=NoiseModel.none())
    yield sim
    sim.close()
