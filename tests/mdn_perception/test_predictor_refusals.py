"""The predictor core refuses what it cannot answer, by reason, and TapHandler never raises."""

import copy

import numpy as np
import pytest
from mdn_perception.mixture import Mixture
from mdn_perception.model_file import load_model, save_model
from mdn_perception.predictor_core import (
    InputRejected,
    ModelSource,
    NoModelYet,
    PredictorCore,
    TapHandler,
    TapSequence,
    to_si,
)
from mdn_perception.trained import (
    MAX_DISPLACEMENT_PX,
    SPREAD_MARGIN_FRACTION,
    SPREAD_MARGIN_PX,
    TrainedModel,
)
from predictor_support import BROKEN_OUTPUTS, broken, train_tiny_models


@pytest.fixture(scope='module')
def three(tmp_path_factory):
    directory = tmp_path_factory.mktemp('three')
    models = train_tiny_models(directory)
    models['dir'] = directory
    return models


def reason(core, x):
    with pytest.raises(InputRejected) as refused:
        core.estimates(x)
    return refused.value.reason


def test_training_stores_the_input_spread_and_the_file_keeps_it(tiny_models, tmp_path):
    model = tiny_models['mdn']
    x = tiny_models['x']
    np.testing.assert_allclose(model.input_spread.low, x.min(axis=0))
    np.testing.assert_allclose(model.input_spread.high, x.max(axis=0))
    loaded = load_model(save_model(model, tmp_path / 'm.pt'))
    np.testing.assert_array_equal(loaded.input_spread.low, model.input_spread.low)
    np.testing.assert_array_equal(loaded.input_spread.high, model.input_spread.high)


def test_out_of_range_against_the_stored_spread_with_its_margin(tiny_models):
    core = PredictorCore([tiny_models['mdn']])
    assert core.spread_known
    x = tiny_models['x']
    assert len(core.estimates(x)) == len(x)  # every training tap is accepted
    spread = tiny_models['mdn'].input_spread
    span = spread.high[2] - spread.low[2]
    margin = SPREAD_MARGIN_FRACTION * span + SPREAD_MARGIN_PX
    tap = x[0].copy()
    tap[2] = spread.high[2] + 0.9 * margin
    core.estimates(tap)  # inside the margin
    tap[2] = spread.high[2] + 1.1 * margin
    with pytest.raises(InputRejected) as refused:
        core.estimates(tap)
    assert refused.value.reason == 'out_of_range' and 'value 2' in str(refused.value)
    tap[2] = spread.low[2] - 1.1 * margin
    assert reason(core, tap) == 'out_of_range'
    for absurd in (1e4, 1e6, 3e38, -3e38):
        assert reason(core, np.full(6, absurd)) == 'out_of_range'


def test_old_files_without_a_spread_are_held_to_the_absolute_bound(tiny_models, tmp_path):
    old = copy.deepcopy(tiny_models['mdn'])
    old.input_spread = None  # as a file written before the spread was stored
    loaded = load_model(save_model(old, tmp_path / 'old.pt'))
    assert loaded.input_spread is None
    core = PredictorCore([loaded])
    assert not core.spread_known
    core.estimates(np.full(6, 0.9 * MAX_DISPLACEMENT_PX))
    for absurd in (1e4, 1e6, 3e38, -1e4):
        assert reason(core, np.full(6, absurd)) == 'out_of_range'
    assert reason(core, [0, 0, np.nan, 0, 0, 0]) == 'not_finite'
    assert reason(core, np.zeros(7)) == 'wrong_length'


def test_the_stacked_path_equals_the_per_model_path(three):
    """One stacked pass and grouped summaries give the numbers to_si(model.predict()) gives."""
    core = PredictorCore([three[q] for q in ('position', 'orientation', 'curvature')])
    x = three['x'][:9]
    reference = {name: to_si(mixture, name) for name, mixture in core.predict(x).items()}
    fast = core.estimates(x)
    assert [e.name for e in fast[0]] == ['position', 'orientation', 'curvature']
    for row in range(len(x)):
        for estimate in fast[row]:
            expected = reference[estimate.name][row]
            assert estimate.unit == expected.unit
            for field in ('mode', 'mean', 'std', 'entropy'):
                assert getattr(estimate, field) == pytest.approx(
                    getattr(expected, field), rel=1e-5, abs=1e-9
                ), (estimate.name, field)
            for field in ('weights', 'means', 'sigmas'):
                np.testing.assert_allclose(
                    getattr(estimate, field), getattr(expected, field), rtol=1e-5, atol=1e-12
                )
    # One tap at a time (the node's case) and many taps (through torch): the same numbers.
    (single,) = core.estimates(x[4])
    for one, batch in zip(single, fast[4], strict=True):
        assert one.entropy == pytest.approx(batch.entropy, rel=1e-6, abs=1e-9)
        np.testing.assert_allclose(one.sigmas, batch.sigmas, rtol=1e-6)
    many = core.estimates(three['x'][:40])
    assert many[3][1].mean == pytest.approx(fast[3][1].mean, rel=1e-5, abs=1e-9)


def test_non_finite_and_absurd_outputs_are_refused(three):
    x = three['x'][0]
    others = [three['orientation'], three['curvature']]
    for head, value, expected in BROKEN_OUTPUTS:
        core = PredictorCore([broken(three['position'], head, value), *others])
        assert reason(core, x) == expected, (head, value)
    nn_core = PredictorCore([three['position'], broken(three['curvature'], 'output', 1e9)])
    assert reason(nn_core, x) == 'absurd_output'


class Raising(TrainedModel):
    """A kind whose predictions raise, as a bug would."""

    kind = 'raising'

    def predict(self, x) -> Mixture:
        raise RuntimeError('model exploded')


def test_handler_counts_every_refusal_and_logs_internal_errors_once(three):
    handler = TapHandler()
    good = three['x'][0]
    outcome = handler.handle(1, good)
    assert outcome.estimates is None and 'tactile_ws/demo.sh' in outcome.log
    handler.core = PredictorCore([three['position'], three['curvature']])
    assert handler.handle(2, good).estimates is not None
    assert handler.handle(3, good[:-1]).estimates is None
    assert handler.handle(4, good, n_markers=5).estimates is None
    assert handler.handle(5, np.full(254, 3e38)).estimates is None
    handler.core = PredictorCore([Raising('curvature', 254, {})])
    first = handler.handle(6, good)
    assert first.estimates is None and first.error and 'model exploded' in first.log
    assert 'Traceback' in first.log
    assert handler.handle(7, good).log == ''  # logged once per kind
    snapshot = handler.health.snapshot()
    assert snapshot == {
        'accepted.taps': '1',
        'rejected.internal_error': '2',
        'rejected.n_markers_mismatch': '1',
        'rejected.no_model': '1',
        'rejected.out_of_range': '1',
        'rejected.wrong_length': '1',
        'rejected.total': '6',
    }
    # Anything at all, not only a model's exception, is caught.
    assert handler.handle('not an id', good).estimates is None
    assert handler.health.rejected['internal_error'] == 3


def test_tap_id_gaps_are_counted():
    taps = TapSequence()
    assert [taps.observe(i) for i in (1, 2, 3, 6, 7, 9)] == [0, 0, 0, 2, 0, 1]
    assert (taps.gaps, taps.missing, taps.restarts) == (2, 3, 0)
    assert taps.observe(1) == 0 and taps.restarts == 1  # a tracker that started again


def test_status_says_no_model_and_how_to_make_one(three, tmp_path):
    handler = TapHandler()
    source = ModelSource(str(tmp_path))
    with pytest.raises(NoModelYet):
        source.load()
    level, message, values = handler.status(source)
    assert level == 'warn' and message.startswith('no model')
    assert 'tactile_ws/demo.sh' in message and 'ros2 run mdn_perception train' in message
    assert values['models_loaded'] == 'false' and 'holds no' in values['models_error']
    handler.core = PredictorCore([three['position']])
    level, message, values = handler.status(source)
    assert (level, values['models_loaded']) == ('ok', 'true')


def test_model_source_loads_models_that_appear_and_reloads_changed_ones(three, tmp_path):
    source = ModelSource(str(tmp_path))
    with pytest.raises(NoModelYet):
        source.load()
    save_model(three['position'], tmp_path / 'position.pt')
    core = source.load()
    assert list(core.models) == ['position']
    assert source.load() is None  # unchanged
    save_model(three['curvature'], tmp_path / 'curvature.pt')
    assert list(source.load().models) == ['position', 'curvature']
    (tmp_path / 'orientation.pt').write_bytes(b'MDN-PERCEPTION-MODEL\n{')
    with pytest.raises(Exception, match='truncated'):
        source.load()
    assert 'truncated' in source.error
    with pytest.raises(Exception, match='truncated'):
        source.load()  # the same broken files are not tried again, still reported
