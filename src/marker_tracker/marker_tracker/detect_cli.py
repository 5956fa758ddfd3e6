"""``detect IMAGE``: find the markers in one snapshot, to tune detection on a sensor.

Prints the number of markers found (and whether it matches --markers); with
--json, the sub-pixel centres as a JSON list of [x, y] in the canonical order
when the count allows a reference, else in detection order. --out saves an
annotated image (green circles: detections; numbers: canonical indices).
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
from .detection import DetectionError, DetectorConfig, MarkerDetector
from .ordering import OrderingError, canonical_order


def _parser() -> argparse.ArgumentParser:
    defaults = DetectorConfig()
    parser = argparse.ArgumentParser(prog='detect', description=__doc__.split('\n')[0].strip('`'))
    parser.add_argument(
        'image', help='image file (any format OpenCV reads; colour is converted to gray)'
    )
    parser.add_argument(
        '--markers', type=int, default=127, help='expected marker count (default 127)'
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
    for field in fields(DetectorConfig):
        if field.name in ('crop', 'mask_center'):
            continue
        value = getattr(defaults, field.name)
        kind = {bool: None, int: int, float: float}[type(value)]
        flag = '--' + field.name.replace('_', '-')
        if kind is None:
            parser.add_argument(flag, action='store_true', help=f'detector {field.name}')
        else:
            parser.add_argument(
                flag, type=kind, default=value, help=f'detector {field.name} (default {value})'
            )
    parser.add_argument(
        '--crop', type=int, nargs=4, metavar=('X', 'Y', 'W', 'H'), help='region of interest, px'
    )
    parser.add_argument(
        '--mask-center', type=float, nargs=2, metavar=('X', 'Y'), help='mask centre in ROI px'
    )
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        values = {f.name: getattr(args, f.name) for f in fields(DetectorConfig)}
        values['crop'] = tuple(args.crop) if args.crop else None
        values['mask_center'] = tuple(args.mask_center) if args.mask_center else None
        detector = MarkerDetector(DetectorConfig(**values))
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


if __name__ == '__main__':
    sys.exit(main())
