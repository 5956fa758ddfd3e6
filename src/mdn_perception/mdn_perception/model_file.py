"""One trained model in one file, loaded without ever running code from it.

Layout: a magic line, one JSON header line, then a ``torch.save`` payload::

    MDN-PERCEPTION-MODEL\\n
    {"format_version": 1, "kind": "mdn", "quantity": "position", "unit": "mm",
     "input_length": 254, "period": null, "payload_bytes": N, "sha256": "..."}\\n
    <N bytes: torch.save({'kind': ..., 'state': model.state(), 'input_spread': ...})>

The payload holds the kind's ``state()``: weights, config, input length, target,
unit and normalisation; and, where training recorded it, the training inputs'
per-input minimum and maximum (``input_spread``: {'low': [...], 'high': [...]}), against
which the predictor refuses out-of-range taps. Files without it (written before it
existed) load with ``input_spread`` None. Where ``train``'s built-in search chose the
settings, the payload also holds its record (``hyperparameter_search``: what it tried, what it
chose). The header's ``period`` is the label's period in
the paper's unit (null: linear), from the training set's declaration
(``TrainedModel.label_period``); files written before it existed have none and get the
quantity's default (``header_period``: orientation 180 deg). It is read with
``torch.load(weights_only=True)``, which only rebuilds tensors and plain containers,
so a file from elsewhere cannot execute anything. The header's length and SHA-256
tell a truncated file from a corrupt one before torch sees a byte. Files are written
to a temporary name, fsynced and renamed, so a crash never leaves half a model.
"""

from __future__ import annotations

import hashlib
import io
import json
import os

import torch
from tactile_common.atomic_file import write_atomically

from .data import default_period
from .trained import InputSpread, TrainedModel, kind_class

MAGIC = b'MDN-PERCEPTION-MODEL\n'
FORMAT_VERSION = 1
_MAX_HEADER = 4096


class ModelFileError(Exception):
    """A model file is missing, truncated, corrupt, of another version, or mismatched."""


def save_model(model: TrainedModel, path) -> str:
    """Write ``model`` atomically to ``path``; returns the path."""
    path = os.fspath(path)
    buffer = io.BytesIO()
    contents = {'kind': model.kind, 'state': model.state()}
    if model.input_spread is not None:
        contents['input_spread'] = model.input_spread.state()
    if model.hyperparameter_search is not None:
        contents['hyperparameter_search'] = model.hyperparameter_search
    torch.save(contents, buffer)
    payload = buffer.getvalue()
    header = {
        'format_version': FORMAT_VERSION,
        'kind': model.kind,
        'quantity': model.quantity,
        'unit': model.unit,
        'input_length': model.input_length,
        'period': model.label_period,
        'payload_bytes': len(payload),
        'sha256': hashlib.sha256(payload).hexdigest(),
    }
    write_atomically(path, MAGIC + json.dumps(header, sort_keys=True).encode() + b'\n' + payload)
    return path


def read_header(path) -> dict:
    """The JSON header of a model file (checks magic and version, not the payload)."""
    header, _ = _read(path, payload=False)
    return header


def header_period(header: dict) -> float | None:
    """The label period a model file's header declares (paper units; None: linear); for a file
    written before headers carried one, its quantity's default (orientation 180 deg, others
    None). ModelFileError for a period that is neither null nor a positive number."""
    if 'period' not in header:
        try:
            return default_period(header['quantity'])
        except ValueError as error:
            raise ModelFileError(f'model file header: {error}') from None
    period = header['period']
    if period is None:
        return None
    if isinstance(period, bool) or not isinstance(period, (int, float)) or not period > 0:
        raise ModelFileError(f'model file header: period {period!r} is not a positive number')
    return float(period)


def read_period(path) -> float | None:
    """The label period of the model in ``path`` (``header_period`` of its header): what the
    loop compares the model's answers modulo."""
    return header_period(read_header(path))


def _read(path, payload: bool = True) -> tuple[dict, bytes]:
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ModelFileError(f'model file {path} is missing')
    if os.path.isdir(path):
        raise ModelFileError(f'model file {path} is a directory')
    with open(path, 'rb') as source:
        magic = source.read(len(MAGIC))
        if magic != MAGIC:
            if MAGIC.startswith(magic):
                raise ModelFileError(f'model file {path} is truncated (ends inside the header)')
            raise ModelFileError(f'{path} is not an mdn_perception model file (no magic line)')
        line = source.readline(_MAX_HEADER)
        if not line.endswith(b'\n'):
            raise ModelFileError(f'model file {path} is truncated or corrupt (header incomplete)')
        try:
            header = json.loads(line)
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ModelFileError(f'model file {path} is corrupt (header: {error})') from None
        if not isinstance(header, dict):
            raise ModelFileError(f'model file {path} is corrupt (header is not an object)')
        version = header.get('format_version')
        if version != FORMAT_VERSION:
            raise ModelFileError(
                f'model file {path} has format version {version}; this code reads '
                f'version {FORMAT_VERSION} (retrain or convert it)'
            )
        missing = {'kind', 'quantity', 'input_length', 'payload_bytes', 'sha256'} - set(header)
        if missing:
            raise ModelFileError(f'model file {path} is corrupt (header lacks {sorted(missing)})')
        if not payload:
            return header, b''
        body = source.read()
    expected = int(header['payload_bytes'])
    if len(body) < expected:
        raise ModelFileError(
            f'model file {path} is truncated: {len(body)} of {expected} payload bytes'
        )
    if len(body) > expected or hashlib.sha256(body).hexdigest() != header['sha256']:
        raise ModelFileError(f'model file {path} is corrupt (payload checksum mismatch)')
    return header, body


def load_model(path, quantity: str | None = None, input_length: int | None = None) -> TrainedModel:
    """Load a model file; ``quantity``/``input_length``, when given, must match it.

    Raises ModelFileError saying whether the file is missing, truncated, corrupt, of
    another format version, or mismatched (unknown kind, other quantity or input length,
    weights that do not fit the network its config describes).
    """
    header, body = _read(path)
    path = os.fspath(path)
    if quantity is not None and header['quantity'] != quantity:
        raise ModelFileError(
            f'model file {path} is mismatched: it predicts {header["quantity"]}, '
            f'{quantity} was expected'
        )
    if input_length is not None and int(header['input_length']) != int(input_length):
        raise ModelFileError(
            f'model file {path} is mismatched: it takes {header["input_length"]} inputs, '
            f'{input_length} were expected'
        )
    try:
        contents = torch.load(io.BytesIO(body), map_location='cpu', weights_only=True)
    except Exception as error:
        raise ModelFileError(f'model file {path} is corrupt (payload: {error})') from None
    if not isinstance(contents, dict) or contents.get('kind') != header['kind']:
        raise ModelFileError(f'model file {path} is mismatched: payload and header disagree')
    try:
        cls = kind_class(header['kind'])
    except KeyError as error:
        raise ModelFileError(f'model file {path} is mismatched: {error.args[0]}') from None
    try:
        model = cls.from_state(contents['state'])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise ModelFileError(
            f'model file {path} is mismatched: its {header["kind"]} state does not fit '
            f'({type(error).__name__}: {error})'
        ) from None
    if model.quantity != header['quantity'] or model.input_length != int(header['input_length']):
        raise ModelFileError(f'model file {path} is mismatched: payload and header disagree')
    if 'input_spread' in contents:
        try:
            model.input_spread = InputSpread.from_state(contents['input_spread'])
        except (KeyError, TypeError, ValueError) as error:
            raise ModelFileError(f'model file {path} is corrupt (input spread: {error})') from None
        if model.input_spread.low.shape != (model.input_length,):
            raise ModelFileError(f'model file {path} is mismatched: input spread of other length')
    search = contents.get('hyperparameter_search')
    if search is not None and not isinstance(search, dict):
        raise ModelFileError(f'model file {path} is corrupt (hyperparameter search record)')
    model.hyperparameter_search = search
    try:
        model.label_period = header_period(header)
    except ModelFileError as error:
        raise ModelFileError(f'model file {path} is corrupt ({error})') from None
    if model.period is not None and model.period != model.label_period:
        raise ModelFileError(
            f'model file {path} is mismatched: its output wraps every {model.period:g} '
            f'{model.unit} but its header declares period {model.label_period}'
        )
    model.model_id = f'{os.path.basename(path)}@{header["sha256"][:12]}'
    return model
