"""``ros2 run sequential_decision ambiguity_map``: where the trained models find taps ambiguous.

    ros2 run sequential_decision ambiguity_map --models models/ --data data/train.h5 \\
        --held-out data/held_out.h5 --out models/ambiguity.json

Runs the position and orientation models in ``--models`` over a labelled data
set and writes a few of their predictive mixtures per true position and
curvature, relative to each tap's truth (``AmbiguityMap``), atomically. The
decision node's active policy reads it (parameter ``ambiguity_map``). With
``--held-out`` (labelled taps the models were not trained on: a fresh simulated
set of another seed) it also measures how often a tap accepted at each entropy in
each region of the map is wrong (``trust.TrustCalibration``) and writes that into
the map: the fused and active policies then accept only at the entropies that have
been trustworthy in the estimate's region. Without it the map carries no
calibration and the policies keep the plain entropy rule.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from mdn_perception.data import FLAT_STIMULUS
from mdn_perception.model_file import ModelFileError, load_model
from tactile_common.dataset import DatasetError, load_dataset

from .ambiguity import AmbiguityMap
from .trust import TrustCalibration


def load_models(folder) -> dict:
    """Every model file in ``folder``, keyed by quantity; ModelFileError when there is none."""
    folder = Path(folder)
    models, problems = {}, []
    for path in sorted(folder.glob('*')):
        if not path.is_file() or path.suffix in ('.json', '.partial', '.h5'):
            continue
        try:
            model = load_model(path)
        except ModelFileError as error:
            problems.append(f'{path.name}: {error}')
            continue
        models[model.quantity] = model
    if not models:
        detail = '; '.join(problems) if problems else 'no files'
        raise ModelFileError(f'no trained model in {folder} ({detail})')
    return models


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='ambiguity_map',
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument('--models', required=True, help='folder of trained model files')
    parser.add_argument('--data', required=True, help='labelled data set (HDF5)')
    parser.add_argument('--out', required=True, help='the map to write (JSON)')
    parser.add_argument(
        '--held-out',
        help='labelled taps the models have not seen (HDF5): calibrate the trust in their entropy',
    )
    args = parser.parse_args(argv)
    try:
        models = load_models(args.models)
        data = load_dataset(args.data)
        held_out = load_dataset(args.held_out) if args.held_out else None
    except (ModelFileError, DatasetError) as error:
        print(f'ambiguity_map: {error}', file=sys.stderr)
        return 1
    x = np.asarray(data.displacement, dtype=np.float32)
    try:
        result = AmbiguityMap.from_models(
            models, x, data.position_mm, data.lroc, data.orientation_deg
        )
        if held_out is not None:
            truth = {
                'position': held_out.position_mm,
                'orientation': held_out.orientation_deg,
                'flat': np.asarray(held_out.stimulus) == FLAT_STIMULUS,
            }
            result.trust = TrustCalibration.from_models(
                models,
                np.asarray(held_out.displacement, dtype=np.float32),
                result.lroc_levels,
                truth,
            )
    except ValueError as error:
        print(f'ambiguity_map: {error}', file=sys.stderr)
        return 1
    result.save(args.out)
    for name, (weights, _means, _sigmas) in result.mixtures.items():
        levels, bins, taps, components = weights.shape
        print(
            f'ambiguity_map: {name}: {taps} taps x {components} components in each of '
            f'{levels} curvature x {bins} position bins'
        )
    if result.trust is None:
        print('ambiguity_map: no --held-out taps: no trust calibration (the plain entropy rule)')
    else:
        print(
            f"ambiguity_map: trust in the models' entropy calibrated on {result.trust.n_taps} "
            f'held-out taps ({args.held_out})'
        )
    print(f'ambiguity_map: wrote {args.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
