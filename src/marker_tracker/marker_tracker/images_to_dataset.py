"""``images_to_dataset``: a folder of tap frames and a labels table -> a tap data set (HDF5).

The way labs collect TacTip data: one image per tap at the bottom of the press,
often a no-contact reference image, and a CSV table with one row per tap (for
example ``image_name, pose_1 ... pose_6, move_1 ... move_6``). With no
configuration it decides what it needs from the folder, prints what it found
and decided and saves it in the report and the data set, so that the same
command on the same folder gives the same set:

- the reference: ``--reference`` frames; else no-contact frames found by rule
  (``find_reference_frames``: a file named ``init``, ``ref``, ``reference``,
  ``rest`` or ``no_contact``, optionally ``_N``, not a row of the table; else the
  rows whose mapped ``contact`` is 0); else built from the taps themselves
  (``tap_reference``: each marker's median position over the taps after
  correspondence). ``--reference TRAIN.h5`` reuses the reference (and marker count
  and detector) of a set this tool wrote, so a test folder shares its training
  folder's reference;
- the detector: ``--detector``, else suggested (``suggest``) from the reference
  frame, or from the first of the sampled taps that gives one.

Every row's frame is detected and matched straight to the reference
(``correspondence``: the frames are isolated, not a stream), and written in
the project's data-set format (``tactile_common.dataset``): the displacement,
the labels mapped with ``--map LABEL=COLUMN``, every other numeric column as an
extra label, the markers matched and filled and the source file per tap. Lost
markers are filled by the project's one rule (``tactile_common.lost_markers``:
the mean displacement of their reference neighbours), as the live tracker
fills them. Rows whose frame is missing, unreadable, of another size than the
reference, or with fewer than ``--min-matched`` markers matched (a quality
gate, default 80 % of the markers) are refused with their name and reason; the
rest converts. Like generate_dataset the output is written to ``OUT.partial``
batch by batch and renamed when complete; an interrupted run resumes with the
same command. A quality report is printed and saved beside the output
(``OUT.report.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import sys
from collections import Counter
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from tactile_common.atomic_file import write_atomically
from tactile_common.dataset import (
    FILLED_COLUMN,
    LABELS,
    DatasetError,
    DatasetWriter,
    add_period_argument,
    load_dataset,
    partial_path,
    period_attrs,
)
from tactile_common.lost_markers import FillError
from tqdm import tqdm

from .correspondence import ReferenceMatcher
from .detection import DetectionError, DetectorConfig, MarkerDetector, load_detector_config
from .ordering import nearest_neighbour_distances
from .suggest import SuggestError, suggest_detector
from .tap_reference import (
    DEFAULT_SAMPLE,
    TapReferenceError,
    reference_from_taps,
    sample_indices,
)
from .tracking import Lattice, MarkerTracker

VERSION = 3
IMAGE_COLUMNS = ('image_name', 'sensor_image')
#: Extra columns the converter itself writes.
OWN_COLUMNS = {
    'n_matched': 'int',
    FILLED_COLUMN: 'int',
    'source_image': 'str',
    'source_row': 'int',
}
#: Default --min-matched: this fraction of the markers (rounded up) must be matched.
MIN_MATCHED_FRACTION = 0.8
REASONS = ('missing_file', 'unreadable_image', 'wrong_size', 'bad_label', 'too_few_markers')
#: A file in --images with one of these names (any extension, optionally numbered ``_N``) that
#: no table row names is a no-contact reference frame.
REFERENCE_NAME = re.compile(r'^(init|ref|reference|rest|no_?contact)([_-]?\d+)?$', re.IGNORECASE)
#: At most this many of the table's no-contact rows become the reference.
MAX_FOUND_REFERENCES = 5
#: Frames tried for a detector suggestion, in order, until one gives the lattice.
SUGGEST_TRIES = 16
#: The suggested mask is widened by this many pin spacings for tap frames.
TAP_MASK_MARGIN = 1.0


class ConversionError(ValueError):
    """The arguments, the table or the reference do not allow a conversion."""


def _parse_map(text: str) -> tuple[str, str]:
    label, sep, column = text.partition('=')
    if not sep or not column:
        raise argparse.ArgumentTypeError(f'expected LABEL=COLUMN, got {text!r}')
    if label not in LABELS:
        raise argparse.ArgumentTypeError(
            f'LABEL must be one of {", ".join(LABELS)}, got {label!r}'
        )
    return label, column


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='images_to_dataset',
        description=__doc__.split('\n')[0].strip('`'),
        epilog='Exit code 0 when written, 2 on bad input, 130 when interrupted (Ctrl-C: the '
        '.partial keeps the taps so far; the same command resumes).',
    )
    parser.add_argument('--images', required=True, help='folder of the tap frames')
    parser.add_argument('--labels', required=True, help='CSV table, one row per tap')
    parser.add_argument(
        '--reference',
        nargs='+',
        help='no-contact reference frame(s), several must agree (the tip still); or a set this '
        'tool wrote (TRAIN.h5), whose reference, markers and detector are reused; default: '
        'frames found by rule, else built from the taps',
    )
    parser.add_argument(
        '--reference-from-taps',
        action='store_true',
        help='build the reference from the taps even when a no-contact frame is found',
    )
    parser.add_argument(
        '--reference-taps',
        type=int,
        default=DEFAULT_SAMPLE,
        help=f'taps sampled evenly over the table for a reference from taps ({DEFAULT_SAMPLE})',
    )
    parser.add_argument(
        '--markers',
        type=int,
        help="markers per frame (default: a reused set's, else counted in the frames)",
    )
    parser.add_argument(
        '--map',
        type=_parse_map,
        action='append',
        default=[],
        metavar='LABEL=COLUMN',
        help='data-set label from a table column, e.g. position_mm=pose_2 (repeatable)',
    )
    parser.add_argument('--detector', help='detector configuration YAML (detect --suggest)')
    parser.add_argument(
        '--image-column',
        help=f'the column naming each frame (default: the first of {", ".join(IMAGE_COLUMNS)})',
    )
    parser.add_argument('--out', required=True, help='the .h5 data set to write')
    parser.add_argument(
        '--min-matched',
        type=int,
        help='quality gate: refuse taps with fewer markers matched (default: '
        f'{MIN_MATCHED_FRACTION * 100:g} %% of --markers, rounded up); the lost markers of '
        'accepted '
        'taps are filled from their neighbours and counted in n_filled',
    )
    parser.add_argument(
        '--contact-threshold-px',
        type=float,
        default=1.0,
        help='contact = largest marker displacement above this, px, unless --map gives it',
    )
    parser.add_argument(
        '--start-angle',
        type=float,
        default=0.0,
        help='canonical order: rings start at the lattice axis nearest this image angle, deg',
    )
    parser.add_argument('--batch', type=int, default=64, help='taps per written batch (64)')
    parser.add_argument('--report', help='where to save the quality report (OUT.report.json)')
    parser.add_argument(
        '--restart', action='store_true', help='discard an unfinished run instead of resuming'
    )
    parser.add_argument('--overwrite', action='store_true', help='replace an existing --out')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    add_period_argument(parser)
    return parser


def _number(text: str) -> float:
    """A table cell as a number; NaN for an empty cell; ValueError otherwise."""
    text = text.strip()
    if not text:
        return math.nan
    if text.lower() in ('true', 'false'):
        return float(text.lower() == 'true')
    return float(text)


def read_table(path: str) -> tuple[list[str], list[dict]]:
    """The CSV's columns and rows; ConversionError when it cannot be read."""
    try:
        with open(path, newline='') as handle:
            reader = csv.DictReader(handle)
            rows = list(reader)
            columns = list(reader.fieldnames or [])
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ConversionError(f'cannot read the labels table {path}: {error}') from error
    if not columns:
        raise ConversionError(f'the labels table {path} has no header row')
    return [c.strip() for c in columns], [
        {(k or '').strip(): (v or '') for k, v in row.items()} for row in rows
    ]


def numeric_columns(columns: list[str], rows: list[dict], skip: set[str]) -> list[str]:
    """Columns (not in ``skip``) whose cells are all numbers or empty, at least one a number."""
    numeric = []
    for column in columns:
        if column in skip:
            continue
        try:
            values = [_number(row.get(column, '')) for row in rows]
        except ValueError:
            continue
        if any(not math.isnan(v) for v in values):
            numeric.append(column)
    return numeric


def _read_grey(path: str):
    """The frame as mono8, or (reason, detail) when it cannot be used."""
    if not os.path.isfile(path):
        return 'missing_file', 'no such file'
    image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if image is None:
        return 'unreadable_image', 'not an image OpenCV can read (corrupt or another format)'
    return image


def build_reference(paths: list[str], detector: MarkerDetector, n_markers: int, start_angle):
    """The tracker's reference from the no-contact frame(s): (tracker, frame shape)."""
    tracker = MarkerTracker(n_markers, reference_frames=len(paths), start_angle_deg=start_angle)
    shape = None
    for path in paths:
        image = _read_grey(path)
        if isinstance(image, tuple):
            raise ConversionError(f'reference {path}: {image[1]}')
        if shape is not None and image.shape != shape:
            raise ConversionError(
                f'reference {path} is {image.shape[::-1]}, the first {shape[::-1]}'
            )
        shape = image.shape
        try:
            result = tracker.update(detector.detect(image))
        except DetectionError as error:
            raise ConversionError(f'reference {path}: {error}') from error
        if result.state == 'waiting':
            raise ConversionError(
                f'reference {path}: {result.message} (try --detector with a configuration from '
                f'`detect {path} --markers {n_markers} --suggest`)'
            )
    return tracker, shape


def default_min_matched(markers: int) -> int:
    """--min-matched when not given: ``MIN_MATCHED_FRACTION`` of the markers, rounded up."""
    return math.ceil(MIN_MATCHED_FRACTION * markers - 1e-9)


def find_reference_frames(images: str, names: list[str], rows: list[dict], maps: dict):
    """No-contact frames found by rule: (paths, the rule that found them), or ([], '').

    First, files in ``images`` named ``init``, ``ref``, ``reference``, ``rest`` or
    ``no_contact`` (optionally ``_N``; any extension) that no row of the table names; else the
    rows (at most ``MAX_FOUND_REFERENCES``) whose mapped ``contact`` label is 0.
    """
    listed = set(names)
    files = sorted(
        name
        for name in os.listdir(images)
        if REFERENCE_NAME.match(os.path.splitext(name)[0])
        and name not in listed
        and os.path.isfile(os.path.join(images, name))
    )
    if files:
        return [os.path.join(images, f) for f in files], f'named {", ".join(files)}'
    column = maps.get('contact')
    if column:
        chosen = []
        for row, name in zip(rows, names, strict=True):
            try:
                untouched = _number(row.get(column, '')) == 0
            except ValueError:
                continue
            if untouched and name:
                chosen.append(name)
        if chosen:
            chosen = chosen[:MAX_FOUND_REFERENCES]
            return [os.path.join(images, n) for n in chosen], (
                f'table rows with {column} = 0: {", ".join(chosen)}'
            )
    return [], ''


@dataclass
class StoredReference:
    """The reference a set written by this tool was converted with (``--reference SET.h5``)."""

    path: str
    positions: np.ndarray
    shape: tuple
    markers: int
    detector: DetectorConfig


def load_stored_reference(path: str) -> StoredReference:
    """The reference, frame size, marker count and detector saved in ``path``'s parameters."""
    try:
        data = load_dataset(path)
    except DatasetError as error:
        raise ConversionError(f'--reference {path}: {error}') from error
    params = data.params
    if 'reference_positions' not in params:
        raise ConversionError(
            f'--reference {path}: not a set written by images_to_dataset {VERSION} or later '
            '(no reference_positions in its parameters)'
        )
    detector = {k: tuple(v) if isinstance(v, list) else v for k, v in params['detector'].items()}
    width, height = params['frame_size']
    return StoredReference(
        path,
        np.array(params['reference_positions'], dtype=np.float64),
        (height, width),
        data.n_markers,
        DetectorConfig(**detector).validated(),
    )


def suggest_from_frames(frames: list[str], markers: int | None, start_angle):
    """(Suggestion, frame path, frames tried) from the first of ``frames`` (at most
    ``SUGGEST_TRIES``) that gives the pin lattice (``suggest.suggest_detector``: the count
    found when ``markers`` is None); (None, None, frames tried) when none does."""
    tried = 0
    for path in frames[:SUGGEST_TRIES]:
        image = _read_grey(path)
        if isinstance(image, tuple):
            continue
        tried += 1
        try:
            return suggest_detector(image, markers, start_angle), path, tried
        except SuggestError:
            continue
    return None, None, tried


def widened_for_taps(suggestion, shape) -> DetectorConfig:
    """The suggestion's configuration with its circular mask ``TAP_MASK_MARGIN`` pin spacings
    wider (and no crop): the suggestion fits the mask just beyond the outer ring of the frame
    it saw, and a tap pushes rim pins outwards and slides the skin."""
    config = suggestion.config
    if config.mask_radius <= 0:
        return config
    x0, y0, width, height = config.crop or (0, 0, shape[1], shape[0])
    cx, cy = config.mask_center or (width / 2.0, height / 2.0)
    radius = config.mask_radius * min(width, height) / 2.0
    radius += TAP_MASK_MARGIN * float(np.median(nearest_neighbour_distances(suggestion.markers)))
    return config.updated(
        crop=None,
        mask_center=(round(x0 + cx, 2), round(y0 + cy, 2)),
        mask_radius=round(min(2.0, radius / (min(shape) / 2.0)), 4),
    )


def _reference_from_tap_frames(paths, detector, n_markers, start_angle, min_matched, quiet):
    """(Lattice, frame shape, decision) for a reference built from the tap frames ``paths``
    (those of the size most of them have)."""
    detected = []
    for path in tqdm(paths, desc='reference: detect taps', unit='tap', disable=quiet):
        image = _read_grey(path)
        if isinstance(image, tuple):
            continue
        try:
            detected.append((os.path.basename(path), image.shape, detector.detect(image)))
        except DetectionError:
            continue
    if not detected:
        raise ConversionError('no sampled tap frame can be read: no reference from the taps')
    shape = Counter(s for _, s, _ in detected).most_common(1)[0][0]
    taps = [(name, points) for name, s, points in detected if s == shape]
    try:
        found = reference_from_taps(taps, n_markers, start_angle, min_matched, progress=not quiet)
    except TapReferenceError as error:
        raise ConversionError(f'no reference from the taps: {error}') from error
    decision = {
        'source': 'taps',
        'rule': "each marker's median position over the sampled taps after correspondence "
        '(marker_tracker.tap_reference)',
        'seed': found.seed,
        'taps_sampled': found.sampled,
        'taps_used': found.used,
        'median_matched': found.median_matched,
        'median_spread_px': round(found.median_spread_px, 3),
    }
    return Lattice(found.positions), shape, decision


def decide_markers_and_detector(args, stored, frames: list[str]):
    """(marker count decision, DetectorConfig, detector decision): --markers or the reused
    set's count, else counted (``suggest_detector``) in the first of ``frames`` that shows a
    pin lattice; --detector, the reused set's, or suggested from that frame (its mask widened
    for taps), else the defaults."""
    if args.markers is not None:
        markers = {'value': args.markers, 'source': 'given --markers'}
    elif stored is not None:
        markers = {'value': stored.markers, 'source': f'reused from {stored.path}'}
    else:
        markers = None
    suggestion, path, tried = None, None, 0
    if markers is None or (not args.detector and stored is None):
        suggestion, path, tried = suggest_from_frames(
            frames, None if markers is None else markers['value'], args.start_angle
        )
    if markers is None:
        if suggestion is None:
            raise ConversionError(
                f'cannot count the pins: none of the {tried} frames tried shows a full '
                'hexagonal pin lattice (`detect FRAME --markers auto --suggest` says why); give '
                '--markers N'
            )
        markers = {
            'value': suggestion.n_markers,
            'source': f'counted in {os.path.basename(path)}: the largest full hexagonal lattice',
        }
    if args.detector:
        try:
            config = load_detector_config(args.detector)
        except ValueError as error:
            raise ConversionError(str(error)) from error
        return markers, config, {'source': f'given: {args.detector}'}
    if stored is not None:
        return markers, stored.detector, {'source': f'reused from {stored.path}'}
    if suggestion is None:
        return (
            markers,
            DetectorConfig(),
            {
                'source': f'defaults: none of the {tried} frames tried gave a suggestion (detect '
                'FRAME --suggest says why)'
            },
        )
    shape = _read_grey(path).shape
    return (
        markers,
        widened_for_taps(suggestion, shape),
        {
            'source': f'suggested from {os.path.basename(path)}, its mask widened by '
            f'{TAP_MASK_MARGIN:g} pin spacing',
            'polarity': suggestion.polarity,
            'spacing_px': round(float(suggestion.spacing_px), 3),
        },
    )


def decide_reference(args, frames, found_by, sample, config, markers, min_matched, stored):
    """(Lattice, frame shape, decision): the reused set's reference, the no-contact ``frames``,
    or the reference built from the ``sample`` of tap frames."""
    detector = MarkerDetector(config)
    if stored is not None:
        lattice, shape = Lattice(stored.positions), stored.shape
        decision = {'source': 'set', 'rule': f'reused from {stored.path}'}
    elif frames:
        tracker, shape = build_reference(frames, detector, markers, args.start_angle)
        lattice = tracker.lattice
        decision = {
            'source': 'frames' if found_by == 'given' else 'found',
            'rule': found_by,
            'frames': [os.path.abspath(p) for p in frames],
        }
    else:
        why = (
            'given --reference-from-taps'
            if args.reference_from_taps
            else 'no no-contact frame given or found (no file named init, ref, reference, rest '
            'or no_contact outside the table, no row with a mapped contact of 0)'
        )
        lattice, shape, decision = _reference_from_tap_frames(
            sample, detector, markers, args.start_angle, min_matched, args.quiet
        )
        decision['why'] = why
    decision['spacing_px'] = round(lattice.spacing, 3)
    decision['frame_size'] = [shape[1], shape[0]]
    return lattice, shape, decision


def print_decisions(decisions: dict) -> None:
    """What the conversion found and decided, before it converts (also in the report)."""
    markers, detector, reference = (
        decisions['markers'],
        decisions['detector'],
        decisions['reference'],
    )
    print(f'markers: {markers["value"]} ({markers["source"]})')
    config = detector['config']
    polarity = f'; {detector["polarity"]}' if 'polarity' in detector else ''
    print(
        f'detector: {detector["source"]}{polarity}; {"dark" if config["invert"] else "bright"} '
        f'pins, threshold {config["threshold"]:g}, window {config["block_size"]} px, '
        f'downscale {config["downscale"]}'
    )
    width, height = reference['frame_size']
    scale = f'pin spacing {reference["spacing_px"]:g} px in {width}x{height} frames'
    if reference['source'] == 'taps':
        print(
            f'reference: {reference["why"]}: built from {reference["taps_used"]} of '
            f'{reference["taps_sampled"]} sampled taps, each marker\'s median position after '
            f'correspondence (seed {reference["seed"]}; a typical pin '
            f'{reference["median_spread_px"]:g} px from it in a tap); {scale}'
        )
    else:
        print(f'reference: {reference["source"]} ({reference["rule"]}); {scale}')


def run(args) -> dict:
    """Convert as ``args`` say; return the quality report."""
    if args.batch < 1:
        raise ConversionError(f'--batch must be >= 1, got {args.batch}')
    if args.markers is not None and args.markers < 7:
        raise ConversionError(f'--markers must be >= 7, got {args.markers}')
    if args.reference_taps < 1:
        raise ConversionError(f'--reference-taps must be >= 1, got {args.reference_taps}')
    if not os.path.isdir(args.images):
        raise ConversionError(f'--images {args.images} is not a folder')
    if os.path.exists(args.out) and not args.overwrite:
        raise ConversionError(f'{args.out} already exists (pass --overwrite to replace it)')
    columns, rows = read_table(args.labels)
    image_column = args.image_column or next((c for c in IMAGE_COLUMNS if c in columns), None)
    if image_column is None or image_column not in columns:
        raise ConversionError(
            f'no image column in {args.labels}: give --image-column '
            f'(columns: {", ".join(columns)})'
        )
    maps = dict(args.map)
    for label, column in maps.items():
        if column not in columns:
            raise ConversionError(f'--map {label}={column}: {args.labels} has no column {column}')
    extras = numeric_columns(columns, rows, {image_column, *maps.values()})
    clash = sorted(set(extras) & set(OWN_COLUMNS))
    if clash:
        raise ConversionError(f'table columns {clash} clash with the converter\'s own columns')
    stored = None
    if args.reference and len(args.reference) == 1 and args.reference[0].endswith('.h5'):
        stored = load_stored_reference(args.reference[0])
    names = [row.get(image_column, '').strip() for row in rows]
    frames, found_by = [], ''
    if stored is None and args.reference:
        frames, found_by = args.reference, 'given'
    elif stored is None and not args.reference_from_taps:
        frames, found_by = find_reference_frames(args.images, names, rows, maps)
    sample = [
        os.path.join(args.images, names[i])
        for i in sample_indices(len(rows), args.reference_taps)
        if names[i]
    ]
    markers, config, detector_decision = decide_markers_and_detector(
        args, stored, frames or sample
    )
    n_markers = markers['value']
    if stored is not None and stored.markers != n_markers:
        raise ConversionError(
            f'--markers {n_markers}, but {stored.path} was converted with {stored.markers}'
        )
    min_matched = default_min_matched(n_markers) if args.min_matched is None else args.min_matched
    if not 1 <= min_matched <= n_markers:
        raise ConversionError(f'--min-matched must be in [1, {n_markers}], got {min_matched}')
    lattice, shape, reference_decision = decide_reference(
        args, frames, found_by, sample, config, n_markers, min_matched, stored
    )
    detector_decision['config'] = asdict(config)
    decisions = {
        'markers': markers,
        'detector': detector_decision,
        'reference': reference_decision,
    }
    print_decisions(decisions)
    matcher = ReferenceMatcher(lattice)
    params = {
        'converter': f'marker_tracker.images_to_dataset {VERSION}',
        'images': os.path.abspath(args.images),
        'labels': os.path.abspath(args.labels),
        'reference': [os.path.abspath(p) for p in args.reference or []],
        'reference_source': decisions['reference'],
        'reference_positions': lattice.reference.tolist(),
        'markers_source': markers['source'],
        'detector_source': decisions['detector']['source'],
        'image_column': image_column,
        'map': maps,
        'extra_labels': extras,
        'detector': asdict(config),
        'min_matched': min_matched,
        'contact_threshold_px': args.contact_threshold_px,
        'start_angle_deg': args.start_angle,
        'unmapped_labels': 'position_mm, orientation_deg, lroc: NaN; stimulus: 0 (unknown); '
        'contact: largest displacement > contact_threshold_px',
        'lost_markers': 'filled: the mean displacement of the measured reference neighbours '
        '(tactile_common.lost_markers), counted per tap in extra/n_filled',
        'frame_size': [shape[1], shape[0]],
    }
    attrs = {
        'source': 'images',
        'params_json': json.dumps(params, sort_keys=True),
        **period_attrs(args.periods),
    }
    convert = RowConverter(
        images=args.images,
        image_column=image_column,
        maps=maps,
        extras=extras,
        shape=shape,
        detector=MarkerDetector(config),
        matcher=matcher,
        min_matched=min_matched,
        contact_threshold_px=args.contact_threshold_px,
    )
    extra_columns = {**{c: 'float' for c in extras}, **OWN_COLUMNS}
    with DatasetWriter(
        args.out,
        n_markers=n_markers,
        attrs=attrs,
        resume=not args.restart,
        extra_columns=extra_columns,
    ) as writer:
        done = int(writer.attrs.get('rows_done', 0))
        refused = json.loads(writer.attrs.get('refused_json', '[]'))
        with tqdm(
            total=len(rows), initial=done, unit='tap', disable=args.quiet, desc='images'
        ) as bar:
            for start in range(done, len(rows), args.batch):
                stop = min(start + args.batch, len(rows))
                batch = []
                for index in range(start, stop):
                    outcome = convert(rows[index], index)
                    if 'reason' not in outcome:
                        batch.append(outcome)
                    else:
                        refused.append(outcome)
                _append(writer, batch, extras, n_markers, stop, refused)
                bar.update(stop - start)
        writer.finish()
    return _report(args, rows, refused, min_matched, n_markers, decisions)


@dataclass
class RowConverter:
    """Turns one table row into a tap (a dict with displacement, labels, extra) or a refusal
    (a dict with row, image, reason, detail)."""

    images: str
    image_column: str
    maps: dict
    extras: list
    shape: tuple
    detector: MarkerDetector
    matcher: ReferenceMatcher
    min_matched: int
    contact_threshold_px: float

    def __call__(self, row: dict, index: int) -> dict:
        name = row.get(self.image_column, '').strip()

        def refuse(reason, detail):
            return {'row': index, 'image': name, 'reason': reason, 'detail': detail}

        if not name:
            return refuse('missing_file', f'empty {self.image_column} cell')
        image = _read_grey(os.path.join(self.images, name))
        if isinstance(image, tuple):
            return refuse(*image)
        if image.shape != self.shape:
            height, width = self.shape
            return refuse(
                'wrong_size',
                f'{image.shape[1]}x{image.shape[0]}, the reference is {width}x{height}',
            )
        try:
            labels = {label: _number(row.get(column, '')) for label, column in self.maps.items()}
            values = {column: _number(row.get(column, '')) for column in self.extras}
        except ValueError as error:
            return refuse('bad_label', str(error))
        try:
            detections = self.detector.detect(image)
        except DetectionError as error:
            return refuse('unreadable_image', str(error))
        found = self.matcher.match(detections)
        matched = len(found.rows)
        reference = self.matcher.lattice.reference
        if matched < self.min_matched:
            why = f': {found.message}' if found.message else ''
            return refuse('too_few_markers', f'{matched} of {len(reference)} markers matched{why}')
        try:
            displacement = self.matcher.lattice.fill(found.positions(detections) - reference)
        except FillError as error:
            return refuse('too_few_markers', str(error))
        if 'contact' not in labels:
            magnitude = np.max(np.hypot(*displacement.T))
            labels['contact'] = float(magnitude > self.contact_threshold_px)
        extra = {
            **values,
            'n_matched': matched,
            FILLED_COLUMN: len(reference) - matched,
            'source_image': name,
            'source_row': index,
        }
        return {'displacement': displacement.reshape(-1), 'labels': labels, 'extra': extra}


def _append(writer, batch, extras, n_markers, rows_done, refused) -> None:
    def label(name, default):
        return np.array([tap['labels'].get(name, default) for tap in batch], dtype=np.float64)

    stimulus = label('stimulus', 0.0)
    writer.append(
        np.array([tap['displacement'] for tap in batch]).reshape(len(batch), 2 * n_markers),
        label('position_mm', math.nan),
        label('orientation_deg', math.nan),
        label('lroc', math.nan),
        np.where(np.isfinite(stimulus), stimulus, 0).astype(np.int16),
        label('contact', 0.0) > 0.5,
        extra={name: [tap['extra'][name] for tap in batch] for name in [*extras, *OWN_COLUMNS]},
        attrs={'rows_done': rows_done, 'refused_json': json.dumps(refused)},
    )


def _report(args, rows, refused, min_matched, n_markers, decisions) -> dict:
    data = load_dataset(args.out)
    matched = data.extra['n_matched']
    filled = data.extra[FILLED_COLUMN]
    reasons = Counter(r['reason'] for r in refused)
    report = {
        'out': os.path.abspath(args.out),
        'rows': len(rows),
        'taps_written': len(data),
        'taps_refused': len(refused),
        'refused_by_reason': {reason: reasons.get(reason, 0) for reason in REASONS},
        'refused': refused,
        'markers': n_markers,
        'decisions': decisions,
        'min_matched': min_matched,
        'markers_matched': {
            'min': int(matched.min()) if len(matched) else None,
            'median': float(np.median(matched)) if len(matched) else None,
            'max': int(matched.max()) if len(matched) else None,
            'taps_with_all': int((matched == n_markers).sum()),
            'histogram': {str(k): int(v) for k, v in sorted(Counter(matched.tolist()).items())},
        },
        'markers_filled': {
            'taps': int((filled > 0).sum()),
            'values': int(2 * filled.sum()),
            'max_per_tap': int(filled.max()) if len(filled) else None,
            'rule': 'the mean displacement of the measured reference neighbours',
        },
    }
    path = args.report or f'{args.out}.report.json'
    write_atomically(path, json.dumps(report, indent=2) + '\n')
    report['report_path'] = path
    return report


def print_report(report: dict) -> None:
    print(
        f'wrote {report["taps_written"]} of {report["rows"]} taps to {report["out"]}; '
        f'refused {report["taps_refused"]}'
    )
    for reason, count in report['refused_by_reason'].items():
        if count:
            print(f'  refused, {reason}: {count}')
    for refusal in report['refused'][:20]:
        print(
            f'    row {refusal["row"]} {refusal["image"]}: {refusal["reason"]} '
            f'({refusal["detail"]})'
        )
    if len(report['refused']) > 20:
        print(f'    ... {len(report["refused"]) - 20} more in the report')
    stats = report['markers_matched']
    if stats['min'] is not None:
        print(
            f'  markers matched per tap: min {stats["min"]}, median {stats["median"]:g}, '
            f'max {stats["max"]} of {report["markers"]}; all matched in '
            f'{stats["taps_with_all"]} taps'
        )
    filled = report['markers_filled']
    print(
        f'  lost markers filled from their neighbours: {filled["values"]} values in '
        f'{filled["taps"]} taps (up to {filled["max_per_tap"] or 0} markers per tap); '
        f'gate --min-matched {report["min_matched"]} of {report["markers"]}'
    )
    print(f'  report: {report["report_path"]}')


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report = run(args)
    except (ConversionError, DatasetError) as error:
        print(f'images_to_dataset: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f'images_to_dataset: interrupted; {partial_path(args.out)} keeps the taps written '
            'so far: run the same command again to resume',
            file=sys.stderr,
        )
        return 130
    print_report(report)
    return 0


if __name__ == '__main__':
    sys.exit(main())
