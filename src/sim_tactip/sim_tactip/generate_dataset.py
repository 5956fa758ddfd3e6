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
from tactile_common.dataset import DatasetError, DatasetWriter, partial_path
from tqdm import tqdm

from .scene import N_STIMULI, SceneConfig, SceneError
from .sim import MAX_DEPTH_MM, MAX_POSITION_MM, TacTipSim

VERSION = '0.1.0'


def parse_stimuli(text: str) -> list[int]:
    """'1-9', '1,3,5-7' -> sorted unique stimulus numbers; unknown ones are an error."""
    chosen = set()
    for part in str(text).split(','):
        part = part.strip()
        if not part:
            continue
        try:
            if '-' in part:
                low, high = (int(v) for v in part.split('-', 1))
                if low > high:
                    raise ValueError
                chosen.update(range(low, high + 1))
            else:
                chosen.add(int(part))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'bad stimulus list {text!r}: use e.g. 1-9 or 1,3,5-7'
            ) from None
    bad = sorted(k for k in chosen if not 1 <= k <= N_STIMULI)
    if bad:
        raise argparse.ArgumentTypeError(f'unknown stimulus {bad[0]}: stimuli are 1..{N_STIMULI}')
    if not chosen:
        raise argparse.ArgumentTypeError('no stimuli given')
    return sorted(chosen)


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be a positive integer, got {text}')
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='generate_dataset', description='Generate a simulated TacTip tap data set (HDF5).'
    )
    parser.add_argument(
        '--stimuli',
        type=parse_stimuli,
        default=parse_stimuli('1-9'),
        help='stimuli to tap, e.g. 1-9 or 1,3,5-7 (default 1-9)',
    )
    parser.add_argument(
        '--taps-per-stimulus',
        type=_positive_int,
        default=1000,
        help='taps per stimulus (default 1000)',
    )
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    parser.add_argument('--out', required=True, help='output file, e.g. train.h5')
    parser.add_argument(
        '--depth-mm',
        type=float,
        default=4.0,
        help='indentation below the crest at the bottom of a tap (default 4 mm: '
        '1 mm above, tapped down 5 mm)',
    )
    parser.add_argument(
        '--position-range-mm',
        type=float,
        default=15.0,
        help='positions uniform in +/- this (mm, default 15)',
    )
    parser.add_argument(
        '--orientation-range-deg',
        type=float,
        default=90.0,
        help='orientations uniform in +/- this (deg, default 90)',
    )
    parser.add_argument(
        '--batch', type=_positive_int, default=250, help='taps per written batch (default 250)'
    )
    parser.add_argument(
        '--scene', default=None, help='scene YAML (default: the one installed with tactile_common)'
    )
    parser.add_argument(
        '--restart',
        action='store_true',
        help='discard an unfinished run of this --out instead of resuming it',
    )
    parser.add_argument(
        '--overwrite', action='store_true', help='replace an existing complete --out'
    )
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def check_args(args) -> None:
    """Value checks argparse cannot do; raise ValueError with the reason."""
    if not np.isfinite(args.depth_mm) or args.depth_mm < 0:
        raise ValueError(
            f'--depth-mm must be >= 0 (indentation below the crest), got {args.depth_mm}'
        )
    if args.depth_mm > MAX_DEPTH_MM:
        raise ValueError(f'--depth-mm {args.depth_mm} exceeds the skin travel ({MAX_DEPTH_MM} mm)')
    if not 0 <= args.position_range_mm <= MAX_POSITION_MM:
        raise ValueError(f'--position-range-mm must be in [0, {MAX_POSITION_MM}]')
    if not 0 <= args.orientation_range_deg <= 180:
        raise ValueError('--orientation-range-deg must be in [0, 180]')
    if os.path.exists(args.out) and not args.overwrite:
        raise ValueError(f'{args.out} already exists (pass --overwrite to replace it)')


def run(args) -> int:
    """Generate the data set described by parsed ``args``; return the number of taps."""
    check_args(args)
    config = SceneConfig.resolve(args.scene)
    sim = TacTipSim(seed=args.seed, scene=config)
    params = {
        'generator': f'sim_tactip.generate_dataset {VERSION}',
        'stimuli': args.stimuli,
        'taps_per_stimulus': args.taps_per_stimulus,
        'depth_mm': args.depth_mm,
        'position_range_mm': args.position_range_mm,
        'orientation_range_deg': args.orientation_range_deg,
        'batch': args.batch,
        'position_frame': 'work frame x of the apex minus the crest x (mm)',
        'orientation': 'sensor yaw about work z (deg)',
        'scene': dataclasses.asdict(config),
        'skin': dataclasses.asdict(sim.skin.model),
        'noise': dataclasses.asdict(sim.noise),
        'lroc': {k: config.lroc(k) for k in range(1, N_STIMULI + 1)},
    }
    attrs = {'source': 'sim', 'seed': args.seed, 'params_json': json.dumps(params, sort_keys=True)}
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
                for index, stimulus in enumerate(args.stimuli):
                    for start in range(0, per, args.batch):
                        if index * per + start < done:
                            continue
                        count = min(args.batch, per - start)
                        sim.rng = np.random.default_rng([args.seed, stimulus, start])
                        position = sim.rng.uniform(
                            -args.position_range_mm, args.position_range_mm, count
                        )
                        orientation = sim.rng.uniform(
                            -args.orientation_range_deg, args.orientation_range_deg, count
                        )
                        displacement, contact = sim.tap_batch(
                            stimulus, position, orientation, args.depth_mm
                        )
                        writer.append(
                            displacement,
                            position,
                            orientation,
                            np.full(count, config.lroc(stimulus)),
                            np.full(count, stimulus),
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
