"""generate_dataset: simulated tap data sets in the tactile_common.dataset format.

    ros2 run sim_tactip generate_dataset --stimuli 1-9 --taps-per-stimulus 1000 \\
        --seed 1 --out train.h5

Positions are uniform in +/- position range (mm across the ridge, work
frame) and orientations uniform in +/- orientation range (deg), as in the
paper. Every batch of taps has its own random stream, derived from (seed,
stimulus, batch), so an interrupted run resumed with the same command gives
exactly the file an uninterrupted run would have given. Train and test sets
come from different seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys

import numpy as np
from tactile_common.dataset import (
    DatasetError,
    DatasetWriter,
    add_period_argument,
    partial_path,
    period_attrs,
)
from tactile_common.tap_sampling import (
    add_output_arguments,
    add_sampling_arguments,
    check_sampling_args,
    sample_batches,
    sampling_params,
)
from tqdm import tqdm

from .scene import N_STIMULI, SceneConfig, SceneError
from .sim import MAX_DEPTH_MM, MAX_POSITION_MM, TacTipSim

VERSION = '0.1.0'


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='generate_dataset',
        description='Generate a simulated TacTip tap data set (HDF5).',
        epilog='Exit code 0 when written, 2 on bad arguments, 130 when interrupted (Ctrl-C: the '
        '.partial keeps the taps so far; the same command resumes).',
    )
    add_sampling_arguments(parser, taps_default=1000)
    parser.add_argument('--out', required=True, help='output file, e.g. train.h5')
    parser.add_argument(
        '--scene', default=None, help='scene YAML (default: the one installed with tactile_common)'
    )
    add_output_arguments(parser)
    add_period_argument(parser)
    return parser


def check_args(args) -> None:
    """Value checks argparse cannot do; raise ValueError with the reason."""
    check_sampling_args(args)
    if args.depth_mm > MAX_DEPTH_MM:
        raise ValueError(f'--depth-mm {args.depth_mm} exceeds the skin travel ({MAX_DEPTH_MM} mm)')
    if args.position_range_mm > MAX_POSITION_MM:
        raise ValueError(f'--position-range-mm must be in [0, {MAX_POSITION_MM}]')
    if os.path.exists(args.out) and not args.overwrite:
        raise ValueError(f'{args.out} already exists (pass --overwrite to replace it)')


def run(args) -> int:
    """Generate the data set described by parsed ``args``; return the number of taps."""
    check_args(args)
    config = SceneConfig.resolve(args.scene)
    sim = TacTipSim(seed=args.seed, scene=config)
    params = {
        'generator': f'sim_tactip.generate_dataset {VERSION}',
        **sampling_params(args),
        'position_frame': 'work frame x of the apex minus the crest x (mm)',
        'orientation': 'sensor yaw about work z (deg)',
        'scene': dataclasses.asdict(config),
        'skin': dataclasses.asdict(sim.skin.model),
        'noise': dataclasses.asdict(sim.noise),
        'lroc': {k: config.lroc(k) for k in range(1, N_STIMULI + 1)},
    }
    attrs = {
        'source': 'sim',
        'seed': args.seed,
        'params_json': json.dumps(params, sort_keys=True),
        **period_attrs(args.periods),
    }
    per = args.taps_per_stimulus
    total = per * len(args.stimuli)
    try:
        with DatasetWriter(
            args.out, n_markers=sim.n_markers, attrs=attrs, resume=not args.restart
        ) as writer:
            done = writer.n_written
            with tqdm(
                total=total,
                initial=done,
                unit='tap',
                disable=args.quiet,
                desc=os.path.basename(args.out),
            ) as bar:
                for taps in sample_batches(
                    args.stimuli,
                    per,
                    args.seed,
                    args.position_range_mm,
                    args.orientation_range_deg,
                    args.batch,
                ):
                    if taps.first < done:
                        continue
                    count = len(taps.position_mm)
                    sim.rng = taps.rng
                    displacement, contact = sim.tap_batch(
                        taps.stimulus, taps.position_mm, taps.orientation_deg, args.depth_mm
                    )
                    writer.append(
                        displacement,
                        taps.position_mm,
                        taps.orientation_deg,
                        np.full(count, config.lroc(taps.stimulus)),
                        np.full(count, taps.stimulus),
                        contact,
                    )
                    bar.update(count)
            writer.finish()
    finally:
        sim.close()
    return total


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        total = run(args)
    except (ValueError, SceneError, DatasetError) as error:
        print(f'generate_dataset: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f'generate_dataset: interrupted; {partial_path(args.out)} keeps the taps written '
            'so far: run the same command again to resume',
            file=sys.stderr,
        )
        return 130
    print(f'wrote {total} taps to {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
