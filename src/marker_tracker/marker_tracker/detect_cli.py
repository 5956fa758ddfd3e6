"""``detect IMAGE``: find the markers in one snapshot, to tune detection on a sensor.

Prints the number of markers found (and whether it matches --markers); with
--json, the sub-pixel centres as a JSON list of [x, y] in the canonical order
when the count allows a reference, else in detection order. --out saves an
annotated image (green circles: detections; numbers: canonical indices).
--suggest finds a detector configuration (ROI, mask, threshold, area limits,
inversion, scale) from one frame of the sensor (no-contact or a tap) and prints it as
YAML, and what it found and decided on stderr; with --markers auto (its default) it finds
the pin count too;
--write-config FILE saves it (the node's ``detector_file``, ``images_to_dataset
--detector`` and ``detect --detector`` read it). Flags override --detector.
Exit status: 0 when the count matches --markers, 1 when it does not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import fields

import cv2

from .annotate import annotate
from .detection import (
    DetectionError,
    DetectorConfig,
    MarkerDetector,
    detector_config_yaml,
    load_detector_config,
    save_detector_config,
)
from .ordering import OrderingError, canonical_order
from .suggest import SuggestError, suggest_detector

#: --markers not given: 127 to detect, found ('auto') with --suggest.
_UNSET = -1


def _marker_count(text: str) -> int | None:
    """--markers: a positive count, or 'auto' (None: find it)."""
    if text == 'auto':
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a count or 'auto', got {text!r}") from None


def _parser() -> argparse.ArgumentParser:
    defaults = DetectorConfig()
    parser = argparse.ArgumentParser(prog='detect', description=__doc__.split('\n')[0].strip('`'))
    parser.add_argument(
        'image', help='image file (any format OpenCV reads; colour is converted to gray)'
    )
    parser.add_argument(
        '--markers',
        type=_marker_count,
        default=_UNSET,
        help="expected marker count, or 'auto': found from the frame (default: 127 to detect, "
        'auto with --suggest)',
    )
    parser.add_argument('--out', help='write an annotated PNG here')
    parser.add_argument(
        '--json', action='store_true', help='print the centres as a JSON list of [x, y]'
    )
    parser.add_argument(
        '--start-angle',
        type=float,
        default=0.0,
        help='canonical order starts at the ring-1 direction nearest this angle, deg (0 = +x)',
    )
    parser.add_argument(
        '--detector', metavar='CFG.yaml', help='detector configuration file (from --suggest)'
    )
    parser.add_argument(
        '--suggest',
        action='store_true',
        help='find a detector configuration from this no-contact frame and print it as YAML',
    )
    parser.add_argument(
        '--write-config', metavar='CFG.yaml', help='with --suggest: also save it to this file'
    )
    for field in fields(DetectorConfig):
        if field.name in ('crop', 'mask_center'):
            continue
        value = getattr(defaults, field.name)
        kind = {bool: None, int: int, float: float}[type(value)]
        flag = '--' + field.name.replace('_', '-')
        if kind is None:
            parser.add_argument(
                flag, action='store_true', default=None, help=f'detector {field.name}'
            )
        else:
            parser.add_argument(flag, type=kind, help=f'detector {field.name} (default {value})')
    parser.add_argument(
        '--crop', type=int, nargs=4, metavar=('X', 'Y', 'W', 'H'), help='region of interest, px'
    )
    parser.add_argument(
        '--mask-center', type=float, nargs=2, metavar=('X', 'Y'), help='mask centre in ROI px'
    )
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.markers is None and not args.suggest:
        print('error: --markers auto needs --suggest (which finds the count)', file=sys.stderr)
        return 2
    if args.markers == _UNSET:
        args.markers = None if args.suggest else 127
    if args.write_config and not args.suggest:
        print('error: --write-config needs --suggest', file=sys.stderr)
        return 2
    try:
        base = load_detector_config(args.detector) if args.detector else DetectorConfig()
        values = {
            f.name: getattr(args, f.name)
            for f in fields(DetectorConfig)
            if getattr(args, f.name, None) is not None
        }
        if args.crop:
            values['crop'] = tuple(args.crop)
        if args.mask_center:
            values['mask_center'] = tuple(args.mask_center)
        detector = MarkerDetector(base.updated(**values))
    except ValueError as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    if not os.path.isfile(args.image):
        print(f'error: no such file: {args.image}', file=sys.stderr)
        return 2
    image = cv2.imread(args.image, cv2.IMREAD_GRAYSCALE)
    if image is None:
        print(f'error: cannot read {args.image} as an image', file=sys.stderr)
        return 2
    if args.suggest:
        return _suggest(image, args)
    try:
        centres = detector.detect(image)
    except DetectionError as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    ordered = None
    try:
        ordered = centres[canonical_order(centres, args.markers, args.start_angle)]
    except OrderingError:
        pass
    verdict = 'as expected' if len(centres) == args.markers else f'expected {args.markers}'
    print(
        f'{len(centres)} markers found in {args.image} ({verdict})',
        file=sys.stderr if args.json else sys.stdout,
    )
    if args.json:
        points = ordered if ordered is not None else centres
        print(json.dumps([[round(float(x), 3), round(float(y), 3)] for x, y in points]))
    if args.out:
        annotated = annotate(image, centres)
        if ordered is not None:
            for i, (x, y) in enumerate(ordered):
                cv2.putText(
                    annotated,
                    str(i),
                    (int(x) + 4, int(y) - 4),
                    cv2.FONT_HERSHEY_PLAIN,
                    0.6,
                    (0, 255, 255),
                    1,
                    cv2.LINE_AA,
                )
        if not cv2.imwrite(args.out, annotated):
            print(f'error: cannot write {args.out}', file=sys.stderr)
            return 2
    return 0 if len(centres) == args.markers else 1


def _suggest(image, args) -> int:
    """Print (and with --write-config save) a configuration found from the reference frame."""
    try:
        found = suggest_detector(image, args.markers, args.start_angle)
    except SuggestError as error:
        print(f'error: {error}', file=sys.stderr)
        return 1
    kind = 'binary (0/255)' if found.binary else 'grey'
    how = 'found' if found.count_found else 'given'
    comment = (
        f'marker_tracker detector configuration suggested by `detect --suggest` from\n'
        f'{os.path.basename(args.image)} ({image.shape[1]}x{image.shape[0]} {kind}): '
        f'{found.found} of {found.n_markers} markers found ({how}), {found.unmasked} blobs '
        f'before the mask, pin spacing {found.spacing_px:.1f} px, '
        f'{"dark" if found.config.invert else "bright"} pins'
    )
    for line in found.lines:
        print(line, file=sys.stderr)
    print(detector_config_yaml(found.config, comment), end='')
    if args.write_config:
        try:
            save_detector_config(found.config, args.write_config, comment)
        except OSError as error:
            print(f'error: cannot write {args.write_config}: {error}', file=sys.stderr)
            return 2
        print(f'wrote {args.write_config}', file=sys.stderr)
    return 0 if found.found == found.n_markers else 1


if __name__ == '__main__':
    sys.exit(main())
