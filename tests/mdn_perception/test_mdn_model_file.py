"""The model file: a round trip, and every kind of bad file refused with its reason."""

import hashlib
import io
import json
import os
import pickle

import numpy as np
import pytest
import torch
from mdn_perception.model_file import MAGIC, ModelFileError, load_model, read_header, save_model
from mdn_perception.trained import TrainedModel, kind_class, register_kind


@pytest.mark.parametrize('kind', ['mdn', 'nn'])
def test_round_trip_predicts_the_same(tmp_path, tiny_models, kind):
    model = tiny_models[kind]
    path = save_model(model, tmp_path / f'{kind}.pt')
    loaded = load_model(path, quantity='position', input_length=6)
    assert (loaded.kind, loaded.quantity, loaded.unit, loaded.input_length) == (
        kind,
        'position',
        'mm',
        6,
    )
    assert loaded.config == model.config
    assert loaded.model_id.startswith(f'{kind}.pt@')
    x = tiny_models['x'][:50]
    before, after = model.predict(x), loaded.predict(x)
    np.testing.assert_array_equal(before.weights, after.weights)
    np.testing.assert_array_equal(before.means, after.means)
    np.testing.assert_array_equal(before.sigmas, after.sigmas)
    assert read_header(path)['kind'] == kind
    assert [p.name for p in tmp_path.iterdir()] == [f'{kind}.pt']  # no temporary left behind


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(ModelFileError, match='missing'):
        load_model(tmp_path / 'none.pt')
    foreign = tmp_path / 'foreign.pt'
    torch.save({'weights': torch.zeros(3)}, foreign)
    with pytest.raises(ModelFileError, match='not an mdn_perception model file'):
        load_model(foreign)


def test_truncated_files_are_named_truncated(tmp_path, tiny_models):
    path = save_model(tiny_models['mdn'], tmp_path / 'm.pt')
    data = open(path, 'rb').read()
    for keep in (len(data) - 1, len(data) // 2, len(MAGIC) + 10, 5):
        cut = tmp_path / f'cut{keep}.pt'
        cut.write_bytes(data[:keep])
        with pytest.raises(ModelFileError, match='truncated'):
            load_model(cut)


def test_corrupt_payload_and_header_are_named_corrupt(tmp_path, tiny_models):
    path = save_model(tiny_models['mdn'], tmp_path / 'm.pt')
    data = bytearray(open(path, 'rb').read())
    data[-100] ^= 0xFF
    flipped = tmp_path / 'flipped.pt'
    flipped.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match='corrupt'):
        load_model(flipped)
    garbled = tmp_path / 'garbled.pt'
    garbled.write_bytes(MAGIC + b'{not json\n' + b'x' * 100)
    with pytest.raises(ModelFileError, match='corrupt'):
        load_model(garbled)


def _rewrite(path, out, edit_header=None, payload=None):
    raw = open(path, 'rb').read()[len(MAGIC) :]
    line, body = raw.split(b'\n', 1)
    header = json.loads(line)
    if payload is not None:
        body = payload
        header.update(payload_bytes=len(body), sha256=hashlib.sha256(body).hexdigest())
    if edit_header:
        edit_header(header)
    out.write_bytes(MAGIC + json.dumps(header).encode() + b'\n' + body)
    return out


def test_other_version_and_mismatches_are_named(tmp_path, tiny_models):
    path = save_model(tiny_models['mdn'], tmp_path / 'm.pt')
    newer = _rewrite(path, tmp_path / 'v2.pt', lambda h: h.update(format_version=2))
    with pytest.raises(ModelFileError, match='format version 2'):
        load_model(newer)
    with pytest.raises(ModelFileError, match='mismatched: it predicts position'):
        load_model(path, quantity='orientation')
    with pytest.raises(ModelFileError, match='mismatched: it takes 6 inputs, 254'):
        load_model(path, input_length=254)
    alien = _rewrite(path, tmp_path / 'alien.pt', lambda h: h.update(kind='forest'))
    with pytest.raises(ModelFileError, match='mismatched'):
        load_model(alien)
    # Weights that do not fit the network the config describes.
    state = tiny_models['mdn'].state()
    state['config'] = {**state['config'], 'units': 17}
    buffer = io.BytesIO()
    torch.save({'kind': 'mdn', 'state': state}, buffer)
    wrong = _rewrite(path, tmp_path / 'wrong.pt', payload=buffer.getvalue())
    with pytest.raises(ModelFileError, match='mismatched: its mdn state does not fit'):
        load_model(wrong)


def test_a_payload_that_would_run_code_is_refused(tmp_path, tiny_models):
    class Payload:
        def __reduce__(self):
            return (os.system, ('touch ' + str(tmp_path / 'pwned'),))

    path = save_model(tiny_models['nn'], tmp_path / 'n.pt')
    evil = _rewrite(
        path,
        tmp_path / 'evil.pt',
        payload=pickle.dumps({'kind': 'nn', 'x': Payload()}, protocol=2),
    )
    with pytest.raises(ModelFileError, match='corrupt'):
        load_model(evil)
    assert not (tmp_path / 'pwned').exists()


def test_kind_registry_lets_another_kind_plug_in(tmp_path):
    class ConstantModel(TrainedModel):
        def __init__(self, quantity, input_length, config, value):
            super().__init__(quantity, input_length, config)
            self.value = value

        def predict(self, x):
            from mdn_perception.mixture import Mixture

            x = self.check_input(x)
            ones = np.ones((len(x), 1))
            return Mixture(ones, ones * self.value, ones)

        def state(self):
            return {**self.metadata(), 'value': torch.tensor(self.value)}

        @classmethod
        def from_state(cls, state):
            return cls(
                state['quantity'], state['input_length'], state['config'], float(state['value'])
            )

    register_kind('constant-test', ConstantModel)
    assert kind_class('constant-test') is ConstantModel
    path = save_model(ConstantModel('curvature', 3, {}, 0.25), tmp_path / 'c.pt')
    loaded = load_model(path)
    assert loaded.unit == 'LROC'
    np.testing.assert_allclose(loaded.predict(np.zeros((2, 3))).mean(), [0.25, 0.25])
    with pytest.raises(ValueError, match='already registered'):
        register_kind('mdn', ConstantModel)
    with pytest.raises(KeyError, match='known kinds'):
        kind_class('nope')
