"""The paper's tap sampling, shared by the simulator's ``generate_dataset`` and the rig's
``collect``: for each chosen stimulus, taps at positions uniform in +/- a range across the crest
(mm) and orientations uniform in +/- a range (deg).

Every batch of taps has its own random stream, derived from (seed, stimulus, first tap of the
batch), so a resumed run draws exactly what an uninterrupted one would have drawn, and the two
tools given the same arguments tap the same poses in the same order.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from .plate import N_STIMULI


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


def positive_int(text: str) -> int:
    """An argparse type: a positive integer."""
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be a positive integer, got {text}')
    return value


def add_sampling_arguments(parser: argparse.ArgumentParser, taps_default: int) -> None:
    """The sampling flags both tools take (--stimuli, --taps-per-stimulus, --seed, --depth-mm,
    --position-range-mm, --orientation-range-deg, --batch)."""
    parser.add_argument(
        '--stimuli',
        type=parse_stimuli,
        default=parse_stimuli('1-9'),
        help='stimuli to tap, e.g. 1-9 or 1,3,5-7 (default 1-9)',
    )
    parser.add_argument(
        '--taps-per-stimulus',
        type=positive_int,
        default=taps_default,
        help=f'taps per stimulus (default {taps_default})',
    )
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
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
        '--batch',
        type=positive_int,
        default=250,
        help='taps per random stream (default 250; part of the seed: keep it to reproduce a set)',
    )


def add_output_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of a tool that writes one data set resumably: --restart, --overwrite, --quiet."""
    parser.add_argument(
        '--restart',
        action='store_true',
        help='discard an unfinished run of this --out instead of resuming it',
    )
    parser.add_argument(
        '--overwrite', action='store_true', help='replace an existing complete --out'
    )
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def check_sampling_args(args) -> None:
    """ValueError with the reason for sampling values argparse cannot check."""
    if not np.isfinite(args.depth_mm) or args.depth_mm < 0:
        raise ValueError(
            f'--depth-mm must be >= 0 (indentation below the crest), got {args.depth_mm}'
        )
    if not (np.isfinite(args.position_range_mm) and args.position_range_mm >= 0):
        raise ValueError(f'--position-range-mm must be >= 0, got {args.position_range_mm}')
    if not 0 <= args.orientation_range_deg <= 180:
        raise ValueError('--orientation-range-deg must be in [0, 180]')


@dataclass(frozen=True)
class TapBatch:
    """One batch of the plan: its taps' labels and its random stream after drawing them."""

    stimulus: int
    first: int  # index of the batch's first tap in the whole plan
    position_mm: np.ndarray
    orientation_deg: np.ndarray
    rng: np.random.Generator  # the simulator's marker noise continues this stream


def sample_batches(
    stimuli,
    taps_per_stimulus: int,
    seed: int,
    position_range_mm: float,
    orientation_range_deg: float,
    batch: int,
) -> Iterator[TapBatch]:
    """The plan's batches in order: stimulus by stimulus, ``batch`` taps at a time."""
    for index, stimulus in enumerate(stimuli):
        for start in range(0, taps_per_stimulus, batch):
            count = min(batch, taps_per_stimulus - start)
            rng = np.random.default_rng([seed, stimulus, start])
            position = rng.uniform(-position_range_mm, position_range_mm, count)
            orientation = rng.uniform(-orientation_range_deg, orientation_range_deg, count)
            yield TapBatch(stimulus, index * taps_per_stimulus + start, position, orientation, rng)


def sampling_params(args) -> dict:
    """The sampling arguments as recorded in a data set's params_json (the seed is the file's
    ``seed`` attribute)."""
    return {
        'stimuli': args.stimuli,
        'taps_per_stimulus': args.taps_per_stimulus,
        'depth_mm': args.depth_mm,
        'position_range_mm': args.position_range_mm,
        'orientation_range_deg': args.orientation_range_deg,
        'batch': args.batch,
    }


__all__ = [
    'TapBatch',
    'add_sampling_arguments',
    'check_sampling_args',
    'parse_stimuli',
    'positive_int',
    'sample_batches',
    'sampling_params',
]
