"""The predictor core without ROS: input checks with reasons, batches, SI conversion."""

import math

import numpy as np
import pytest
from mdn_perception.mixture import Mixture
from mdn_perception.model_file import ModelFileError, save_model
from mdn_perception.predictor_core import (
    InputRejected,
    NoModelYet,
    PredictorCore,
    model_paths,
    to_si,
)


def test_checks_name_the_reason(tiny_models):
    core = PredictorCore([tiny_models['mdn']])
    with pytest.raises(InputRejected) as wrong:
        core.check(np.zeros(5))
    assert wrong.value.reason == 'wrong_length' and 'the models take 6' in str(wrong.value)
    with pytest.raises(InputRejected) as nan:
        core.check([0, 0, np.nan, 0, 0, 0])
    assert nan.value.reason == 'not_finite'


def test_batch_predictions_equal_one_at_a_time(tiny_models):
    core = PredictorCore([tiny_models['mdn']])
    x = tiny_models['x'][:20]
    batch = core.estimates(x)
    assert len(batch) == 20 and len(batch[0]) == 1
    for row in (0, 7, 19):
        (single,) = core.estimates(x[row])[0]
        assert single.mode == pytest.approx(batch[row][0].mode)
        assert single.entropy == pytest.approx(batch[row][0].entropy)


def test_si_conversion_of_orientation_and_curvature():
    mixture = Mixture([[0.5, 0.5]], [[30.0, 40.0]], [[2.0, 4.0]], period=180.0)
    (estimate,) = to_si(mixture, 'orientation')
    assert estimate.unit == 'rad'
    assert estimate.mode == pytest.approx(math.radians(30.0))
    np.testing.assert_allclose(estimate.sigmas, np.radians([2.0, 4.0]))
    assert estimate.entropy == pytest.approx(mixture.entropy()[0] + math.log(math.pi / 180))
    (lroc,) = to_si(Mixture([[1.0]], [[0.7]], [[0.1]]), 'curvature')
    assert (lroc.unit, lroc.mean, lroc.std) == ('lroc', pytest.approx(0.7), pytest.approx(0.1))


def test_model_paths_and_mismatched_input_lengths(tmp_path, tiny_models):
    save_model(tiny_models['mdn'], tmp_path / 'a.pt')
    save_model(tiny_models['mdn'], tmp_path / 'b.pt')
    (tmp_path / 'notes.txt').write_text('not a model')
    assert model_paths(str(tmp_path)) == [str(tmp_path / 'a.pt'), str(tmp_path / 'b.pt')]
    assert model_paths(f' {tmp_path}/a.pt , {tmp_path}/b.pt') == [
        f'{tmp_path}/a.pt',
        f'{tmp_path}/b.pt',
    ]
    with pytest.raises(ModelFileError, match='no model files'):
        model_paths('')
    with pytest.raises(NoModelYet, match='missing'):
        model_paths(f'{tmp_path}/a.pt,{tmp_path}/c.pt')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(NoModelYet, match='holds no'):
        model_paths(str(tmp_path / 'empty'))
    other = tiny_models['nn']
    other.quantity = 'curvature'
    other.input_length = 7
    try:
        with pytest.raises(ModelFileError, match='different input lengths'):
            PredictorCore([tiny_models['mdn'], other])
    finally:
        other.quantity, other.input_length = 'position', 6
