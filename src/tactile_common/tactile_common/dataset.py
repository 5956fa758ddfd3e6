"""The tap data-set file format: HDF5 written so an interruption never lies.

One row per tap: ``displacement`` (N, 2*n_markers) float32 pixels (x0, y0,
x1, y1, ...), labels ``position_mm``, ``orientation_deg``, ``lroc`` (float32),
``stimulus`` (int16, 1..9, 0 = unknown) and ``contact`` (bool). Optional extra
per-row columns live in the group ``extra/``, each of kind 'float' (float64),
'int' (int64) or 'str' (UTF-8): further labels of a lab's table, the number of
markers matched, source file names. Files without the group (written before it
existed) read as having no extra columns. ``n_filled`` (int), where present,
counts the tap's lost markers whose displacement the converter filled by the
one lost-marker rule (``tactile_common.lost_markers``); -1 = not known. The
displacement is finite: a file with NaN there (lost markers written as NaN by an
``images_to_dataset`` before the rule) is named by ``require_finite``. File
attributes: ``format_version``, ``n_markers``, ``source`` ('sim', 'recording' or
'images'), ``params_json``, ``seed``, ``complete``; and, where the set's maker declared
them (``--period orientation_deg=360``), ``periods_json``: a JSON object mapping label
columns to their period in the column's unit, or null for a linear label (a straight
edge's orientation repeats every 360 deg, a ridge's every 180 deg). A column not
declared there (every column of a file written before it existed) has no declared
period, and its users keep their own default (``Dataset.periods``).

A writer fills ``PATH.partial``; only ``finish()`` marks it complete, fsyncs
it and renames it to ``PATH``. So a file at ``PATH`` is always whole, and an
interrupted run leaves a ``.partial`` that ``resume=True`` continues. The
``n_rows`` attribute is updated after every appended batch, so rows of a
batch that was being written when the process died are dropped on resume.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, field

import h5py
import numpy as np

FORMAT_VERSION = 1
LABELS = ('position_mm', 'orientation_deg', 'lroc', 'stimulus', 'contact')
DTYPES = {
    'displacement': np.float32,
    'position_mm': np.float32,
    'orientation_deg': np.float32,
    'lroc': np.float32,
    'stimulus': np.int16,
    'contact': np.bool_,
}
SOURCES = ('sim', 'recording', 'images')
#: The extra column counting each tap's filled lost markers (-1 = not known).
FILLED_COLUMN = 'n_filled'
EXTRA_GROUP = 'extra'
EXTRA_KINDS = {
    'float': np.dtype(np.float64),
    'int': np.dtype(np.int64),
    'str': h5py.string_dtype('utf-8'),
}


#: The label columns a period may be declared for (``--period COLUMN=VALUE``).
PERIODIC_COLUMNS = ('position_mm', 'orientation_deg', 'lroc')
PERIODS_ATTR = 'periods_json'


class DatasetError(Exception):
    """A data-set file is missing, incomplete, malformed or cannot be written."""


def parse_period(text: str) -> tuple[str, float | None]:
    """``'orientation_deg=360'`` -> ('orientation_deg', 360.0); ``'=none'`` -> None (linear).

    ValueError, naming the choices, for another column or a value that is not a positive
    number or 'none'.
    """
    column, sep, value = str(text).partition('=')
    column, value = column.strip(), value.strip().lower()
    if not sep or column not in PERIODIC_COLUMNS:
        raise ValueError(
            f'--period {text!r}: expected COLUMN=PERIOD with COLUMN one of '
            f'{", ".join(PERIODIC_COLUMNS)} (e.g. orientation_deg=360, =180 or =none)'
        )
    if value == 'none':
        return column, None
    try:
        period = float(value)
    except ValueError:
        period = float('nan')
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f'--period {text!r}: the period must be a positive number or none')
    return column, period


def add_period_argument(parser) -> None:
    """The converters' ``--period COLUMN=PERIOD`` option (repeatable), parsed to pairs."""

    def parsed(text):
        try:
            return parse_period(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    parser.add_argument(
        '--period',
        dest='periods',
        action='append',
        type=parsed,
        default=[],
        metavar='COLUMN=PERIOD',
        help='declare a label\'s period, stored with the set: orientation_deg=360 (a straight '
        'edge), =180 (a ridge) or =none (linear); repeatable. Undeclared: the trainer\'s '
        'default (orientation 180 deg)',
    )


def period_attrs(periods) -> dict:
    """The writer attribute declaring ``periods`` ((column, period) pairs or a dict); {} for
    none, so a set made without ``--period`` is the file it always was."""
    declared = dict(periods or {})
    for column, period in declared.items():
        parse_period(f'{column}={"none" if period is None else period}')
    if not declared:
        return {}
    return {PERIODS_ATTR: json.dumps(declared, sort_keys=True)}


def partial_path(path: str) -> str:
    """Where a writer keeps the file until it is complete."""
    return os.fspath(path) + '.partial'


def _default_attrs(n_markers: int) -> dict:
    return {
        'format_version': FORMAT_VERSION,
        'n_markers': n_markers,
        'source': 'sim',
        'params_json': '{}',
        'seed': -1,
        'complete': False,
        'n_rows': 0,
    }


def _plain(value):
    """An HDF5 attribute value as a plain Python value."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


class DatasetWriter:
    """Append tap batches to ``path + '.partial'``; ``finish()`` publishes ``path``.

    ``attrs`` may set ``source``, ``params_json`` (a JSON string, or a dict that
    is serialised), ``seed`` and any other scalar attribute. With
    ``resume=True`` an existing ``.partial`` is continued (its attributes must
    agree with ``attrs``, ``n_markers`` and ``extra_columns``); without one a new
    file is started. ``extra_columns`` maps the names of extra per-row columns
    to their kind ('float', 'int' or 'str'); every ``append`` then gives them.
    Leaving the ``with`` block without ``finish()`` keeps the ``.partial``.
    """

    def __init__(
        self,
        path,
        n_markers: int = 127,
        attrs: dict | None = None,
        resume: bool = False,
        extra_columns: dict[str, str] | None = None,
    ):
        if n_markers <= 0:
            raise DatasetError(f'n_markers must be positive, got {n_markers}')
        self.extra_columns = dict(extra_columns or {})
        for name, kind in self.extra_columns.items():
            if kind not in EXTRA_KINDS:
                raise DatasetError(
                    f'extra column {name!r}: kind must be one of {sorted(EXTRA_KINDS)}, '
                    f'got {kind!r}'
                )
            if not name or '/' in name or name == '.':
                raise DatasetError(f'extra column name {name!r} is not a valid HDF5 name')
        self.path = os.fspath(path)
        self.partial = partial_path(self.path)
        self.n_markers = int(n_markers)
        wanted = dict(attrs or {})
        if isinstance(wanted.get('params_json'), dict):
            wanted['params_json'] = json.dumps(wanted['params_json'], sort_keys=True)
        if 'source' in wanted and wanted['source'] not in SOURCES:
            raise DatasetError(f"source must be one of {SOURCES}, got {wanted['source']!r}")
        for reserved in ('complete', 'n_rows', 'format_version', 'n_markers'):
            wanted.pop(reserved, None)
        directory = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(directory):
            raise DatasetError(f'cannot write {self.path}: directory {directory} does not exist')
        if not os.access(directory, os.W_OK):
            raise DatasetError(f'cannot write {self.path}: directory {directory} is not writable')
        if resume and os.path.exists(self.partial):
            self._file = self._open_existing(wanted)
        else:
            self._file = self._create(wanted)

    def _create(self, wanted: dict) -> h5py.File:
        try:
            handle = h5py.File(self.partial, 'w')
        except OSError as error:
            raise DatasetError(f'cannot create {self.partial}: {error}') from error
        for key, value in {**_default_attrs(self.n_markers), **wanted}.items():
            handle.attrs[key] = value
        width = 2 * self.n_markers
        handle.create_dataset(
            'displacement',
            shape=(0, width),
            maxshape=(None, width),
            dtype=np.float32,
            chunks=(256, width),
        )
        for name in LABELS:
            handle.create_dataset(
                name, shape=(0,), maxshape=(None,), dtype=DTYPES[name], chunks=(4096,)
            )
        if self.extra_columns:
            group = handle.create_group(EXTRA_GROUP)
            for name, kind in self.extra_columns.items():
                group.create_dataset(
                    name, shape=(0,), maxshape=(None,), dtype=EXTRA_KINDS[kind], chunks=(4096,)
                )
        handle.flush()
        return handle

    def _open_existing(self, wanted: dict) -> h5py.File:
        try:
            handle = h5py.File(self.partial, 'r+')
        except OSError as error:
            raise DatasetError(
                f'cannot resume {self.partial}: not a readable HDF5 file '
                f'({error}); delete it to start again'
            ) from error
        try:
            _check_layout(handle, self.partial)
            stored = {key: _plain(value) for key, value in handle.attrs.items()}
            if stored['n_markers'] != self.n_markers:
                raise DatasetError(
                    f'cannot resume {self.partial}: it has {stored["n_markers"]} '
                    f'markers, this run {self.n_markers}'
                )
            for key, value in wanted.items():
                if key in stored and stored[key] != _plain(value):
                    raise DatasetError(
                        f'cannot resume {self.partial}: attribute {key!r} is {stored[key]!r} '
                        f'in the file but {value!r} in this run; delete it to start again'
                    )
            present = _extra_kinds(handle)
            if present != self.extra_columns:
                raise DatasetError(
                    f'cannot resume {self.partial}: its extra columns are {present}, this '
                    f'run writes {self.extra_columns}; delete it to start again'
                )
            rows = int(stored.get('n_rows', 0))
            for name in ('displacement',) + LABELS:
                handle[name].resize(rows, axis=0)
            for name in self.extra_columns:
                handle[EXTRA_GROUP][name].resize(rows, axis=0)
        except Exception:
            handle.close()
            raise
        return handle

    @property
    def n_written(self) -> int:
        """Rows safely in the file (including those of a resumed run)."""
        return int(self._file.attrs['n_rows'])

    @property
    def attrs(self) -> dict:
        """The file's attributes as plain values (a resumed run reads its progress here)."""
        return {key: _plain(value) for key, value in self._file.attrs.items()}

    def append(
        self,
        displacement,
        position_mm,
        orientation_deg,
        lroc,
        stimulus,
        contact,
        extra: dict | None = None,
        attrs: dict | None = None,
    ) -> None:
        """Append one batch of rows (possibly none) and flush it to disk.

        ``extra`` gives every extra column's values for the batch; ``attrs`` are
        scalar attributes written with it (a converter's progress), on disk before
        the row count that commits the batch.
        """
        columns = {'displacement': np.asarray(displacement, dtype=np.float32)}
        for name, values in zip(
            LABELS, (position_mm, orientation_deg, lroc, stimulus, contact), strict=True
        ):
            columns[name] = np.atleast_1d(np.asarray(values)).astype(DTYPES[name])
        batch = columns['displacement']
        if batch.ndim == 1:
            batch = columns['displacement'] = batch[None, :]
        if batch.ndim != 2 or batch.shape[1] != 2 * self.n_markers:
            raise DatasetError(
                f'displacement must be (N, {2 * self.n_markers}), '
                f'got {tuple(np.shape(displacement))}'
            )
        rows = batch.shape[0]
        for name in LABELS:
            if columns[name].shape != (rows,):
                raise DatasetError(f'{name} must have shape ({rows},), got {columns[name].shape}')
        extra = dict(extra or {})
        if set(extra) != set(self.extra_columns):
            raise DatasetError(
                f'extra columns must be exactly {sorted(self.extra_columns)}, got {sorted(extra)}'
            )
        for name, values in extra.items():
            kind = self.extra_columns[name]
            values = np.atleast_1d(np.asarray(values, dtype=object if kind == 'str' else None))
            if values.shape != (rows,):
                raise DatasetError(
                    f'extra column {name} must have shape ({rows},), got {values.shape}'
                )
            columns[f'{EXTRA_GROUP}/{name}'] = (
                np.array([str(v) for v in values], dtype=object)
                if kind == 'str'
                else values.astype(EXTRA_KINDS[kind])
            )
        start = self.n_written
        for name, values in columns.items():
            dataset = self._file[name]
            dataset.resize(start + rows, axis=0)
            dataset[start : start + rows] = values
        for key, value in (attrs or {}).items():
            if key in _default_attrs(self.n_markers):
                raise DatasetError(f'attribute {key!r} is the writer\'s own')
            self._file.attrs[key] = value
        self._file.flush()
        self._file.attrs['n_rows'] = start + rows
        self._file.flush()

    def finish(self) -> str:
        """Mark the file complete, fsync it and rename it to ``path``; return ``path``."""
        self._file.attrs['complete'] = True
        self._file.flush()
        self._file.close()
        with open(self.partial, 'rb+') as raw:
            os.fsync(raw.fileno())
        os.replace(self.partial, self.path)
        directory = os.open(os.path.dirname(os.path.abspath(self.path)), os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)
        return self.path

    def close(self) -> None:
        """Close without finishing: the ``.partial`` stays, resumable."""
        if self._file.id.valid:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
        return False


@dataclass
class Dataset:
    """A loaded data set: one numpy array per column, plus the file attributes."""

    displacement: np.ndarray
    position_mm: np.ndarray
    orientation_deg: np.ndarray
    lroc: np.ndarray
    stimulus: np.ndarray
    contact: np.ndarray
    attrs: dict = field(default_factory=dict)
    #: Extra per-row columns by name (strings as an object array of str); {} when none.
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.displacement.shape[0])

    @property
    def n_markers(self) -> int:
        return int(self.attrs['n_markers'])

    @property
    def params(self) -> dict:
        """``params_json`` decoded."""
        return json.loads(self.attrs.get('params_json', '{}'))

    @property
    def periods(self) -> dict[str, float | None]:
        """The label periods its maker declared (``periods_json``): column -> period in the
        column's unit, or None (declared linear); {} when none were declared. DatasetError
        for a malformed declaration."""
        text = self.attrs.get(PERIODS_ATTR)
        if text is None:
            return {}
        try:
            declared = json.loads(text)
            if not isinstance(declared, dict):
                raise ValueError('not a JSON object')
            for column, period in declared.items():
                parse_period(f'{column}={"none" if period is None else period}')
        except ValueError as error:
            raise DatasetError(f'malformed {PERIODS_ATTR} attribute {text!r}: {error}') from None
        return {c: None if p is None else float(p) for c, p in declared.items()}

    @property
    def n_filled(self) -> np.ndarray | None:
        """(N,) lost markers filled per tap (-1 = not known), or None when not recorded."""
        return self.extra.get(FILLED_COLUMN)


def require_finite(data: Dataset, path) -> None:
    """Raise DatasetError, saying how to fill them, when the displacement holds NaN or inf.

    Converters fill lost markers by the one rule (``tactile_common.lost_markers``) from the
    reference lattice, which a data set does not hold; so an older set with NaN for its lost
    markers is converted again rather than filled on load.
    """
    bad = ~np.isfinite(data.displacement)
    if not bad.any():
        return
    rows = int(bad.any(axis=1).sum())
    markers = int(bad.reshape(len(data), -1, 2).any(axis=2).sum())
    source = data.attrs.get('source')
    how = {
        'images': 'convert the folder again with the current `ros2 run marker_tracker '
        'images_to_dataset` (same arguments; its --min-matched is now a quality gate, '
        'default 80 % of the markers)',
        'recording': 'convert the recording again with the current `ros2 run tactip_driver '
        'mcap_to_dataset`',
    }.get(source, 'regenerate or convert it again with the current tools')
    raise DatasetError(
        f'{os.fspath(path)}: {markers} lost markers in {rows} of {len(data)} taps are '
        f'NaN or inf (written before lost markers were filled from their neighbours); {how}: '
        'it fills them by the one rule (tactile_common.lost_markers) and counts them in '
        f'extra/{FILLED_COLUMN}'
    )


def _extra_kinds(handle: h5py.File) -> dict[str, str]:
    """The extra columns of an open file and their kinds."""
    if EXTRA_GROUP not in handle:
        return {}
    kinds = {}
    for name, dataset in handle[EXTRA_GROUP].items():
        if h5py.check_string_dtype(dataset.dtype) is not None:
            kinds[name] = 'str'
        else:
            kinds[name] = 'float' if dataset.dtype.kind == 'f' else 'int'
    return kinds


def _check_layout(handle: h5py.File, path: str) -> None:
    for key in ('format_version', 'n_markers', 'complete'):
        if key not in handle.attrs:
            raise DatasetError(f'{path} is not a tap data set: attribute {key!r} missing')
    version = _plain(handle.attrs['format_version'])
    if version != FORMAT_VERSION:
        raise DatasetError(
            f'{path} has format_version {version}, this code reads {FORMAT_VERSION}'
        )
    for name in ('displacement',) + LABELS:
        if name not in handle:
            raise DatasetError(f'{path} is not a tap data set: dataset {name!r} missing')
    width = 2 * int(_plain(handle.attrs['n_markers']))
    shape = handle['displacement'].shape
    if len(shape) != 2 or shape[1] != width:
        raise DatasetError(f'{path}: displacement has shape {shape}, expected (N, {width})')


def load_dataset(path, allow_incomplete: bool = False) -> Dataset:
    """Read a whole data set into memory.

    Raises DatasetError for a missing file, a file that is not a tap data set,
    inconsistent column lengths, or (unless ``allow_incomplete``) a file whose
    ``complete`` flag is not set.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        hint = (
            ' (an unfinished run left a .partial: resume it)'
            if os.path.exists(partial_path(path))
            else ''
        )
        raise DatasetError(f'data set {path} does not exist{hint}')
    try:
        handle = h5py.File(path, 'r')
    except OSError as error:
        raise DatasetError(f'{path} is not a readable HDF5 file: {error}') from error
    with handle:
        _check_layout(handle, path)
        attrs = {key: _plain(value) for key, value in handle.attrs.items()}
        if not bool(attrs['complete']) and not allow_incomplete:
            raise DatasetError(f'data set {path} is incomplete (complete flag not set)')
        columns = {name: handle[name][...] for name in ('displacement',) + LABELS}
        extra = {}
        for name, kind in _extra_kinds(handle).items():
            dataset = handle[EXTRA_GROUP][name]
            extra[name] = (
                np.array(dataset.asstr()[...], dtype=object) if kind == 'str' else dataset[...]
            )
    rows = columns['displacement'].shape[0]
    if 'n_rows' in attrs:
        rows = min(rows, int(attrs['n_rows']))
    for name, values in columns.items():
        if values.shape[0] < rows:
            raise DatasetError(
                f'{path}: column {name} has {values.shape[0]} rows, displacement has {rows}'
            )
        columns[name] = values[:rows]
    for name, values in extra.items():
        if values.shape[0] < rows:
            raise DatasetError(
                f'{path}: extra column {name} has {values.shape[0]} rows, displacement has {rows}'
            )
        extra[name] = values[:rows]
    return Dataset(attrs=attrs, extra=extra, **columns)
