"""plot_dataset: pictures of a tap data set that show where it aliases.

    ros2 run sim_tactip plot_dataset FILE.h5 [--out-dir DIR] [--images N]

Writes into DIR (default FILE_plots/ beside the file):
- displacement_vs_position.png: per stimulus, the mean marker displacement
  magnitude (px) of every tap against its position (mm), with the binned mean
  and the free-space noise level: the flat curve of stimulus 9 and the
  free-space tails of the sharp stimuli are the aliasing regions;
- tap_KK_pPP_oOO.png: camera frames rendered from a few taps' displacements
  (reference positions + displacement), and taps_montage.png of them.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

import cv2
import numpy as np
from tactile_common.dataset import DatasetError, load_dataset

#: (stimulus, position mm, orientation deg) of the taps whose frames are drawn.
SHOWCASE = [
    (1, 0.0, 0.0),
    (1, 14.0, 0.0),
    (5, 0.0, 45.0),
    (5, 13.0, 0.0),
    (9, 0.0, 0.0),
    (9, 13.0, 0.0),
]


def mean_magnitude(displacement: np.ndarray) -> np.ndarray:
    """Mean over markers of |displacement| (px) for each tap."""
    d = displacement.reshape(len(displacement), -1, 2)
    return np.hypot(d[..., 0], d[..., 1]).mean(axis=1)


def _save_atomically(path: str, write) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    handle, temp = tempfile.mkstemp(suffix=os.path.splitext(path)[1], dir=directory)
    os.close(handle)
    try:
        write(temp)
        os.replace(temp, path)
    except BaseException:
        if os.path.exists(temp):
            os.unlink(temp)
        raise


def plot_position_curves(data, path: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    magnitude = mean_magnitude(data.displacement)
    stimuli = sorted(int(k) for k in np.unique(data.stimulus))
    free = magnitude[~data.contact]
    noise = float(np.percentile(free, 99)) if len(free) else None
    cols = 3
    rows = int(np.ceil(len(stimuli) / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False, sharex=True, sharey=True
    )
    bins = np.arange(-15.5, 16.0, 1.0)
    for ax, k in zip(axes.flat, stimuli, strict=False):
        sel = data.stimulus == k
        p, m = data.position_mm[sel], magnitude[sel]
        ax.scatter(p, m, s=3, alpha=0.35, color='tab:blue', label='taps')
        which = np.digitize(p, bins)
        centres = [(bins[i - 1] + bins[i]) / 2 for i in range(1, len(bins)) if np.any(which == i)]
        means = [m[which == i].mean() for i in range(1, len(bins)) if np.any(which == i)]
        ax.plot(centres, means, color='black', lw=1.5, label='binned mean')
        if noise is not None:
            ax.axhline(noise, color='tab:red', ls='--', lw=1, label='free-space 99%')
        lroc = float(data.lroc[sel][0])
        ax.set_title(f'stimulus {k} (LROC {lroc:.2f})')
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('position (mm)')
    for ax in axes[:, 0]:
        ax.set_ylabel('mean marker displacement (px)')
    for ax in list(axes.flat)[len(stimuli) :]:
        ax.set_visible(False)
    axes.flat[0].legend(loc='upper right', fontsize=7)
    fig.suptitle(f'{os.path.basename(path)}: displacement vs position, all orientations')
    fig.tight_layout()
    _save_atomically(path, lambda temp: fig.savefig(temp, dpi=110))
    plt.close(fig)


def render_taps(data, out_dir: str, count: int) -> list[str]:
    """Camera frames of the showcase taps nearest to the listed poses; their paths."""
    from .sim import TacTipSim

    if data.n_markers != 127:
        return []
    written = []
    tiles = []
    with TacTipSim(seed=0) as sim:
        reference = sim.reference_positions()
        for k, p, o in SHOWCASE[:count]:
            sel = np.flatnonzero(data.stimulus == k)
            if not len(sel):
                continue
            wrap = (data.orientation_deg[sel] - o + 90) % 180 - 90
            best = sel[np.argmin(np.hypot(data.position_mm[sel] - p, wrap / 6.0))]
            positions = reference + data.displacement[best].reshape(-1, 2)
            image = sim.render(positions)
            label = (
                f'stim {k} p={data.position_mm[best]:+.1f} mm '
                f'o={data.orientation_deg[best]:+.0f} deg'
            )
            path = os.path.join(
                out_dir,
                f'tap_{k:02d}_p{data.position_mm[best]:+05.1f}'
                f'_o{data.orientation_deg[best]:+04.0f}.png',
            )
            _save_atomically(path, lambda temp, image=image: cv2.imwrite(temp, image))
            written.append(path)
            tile = cv2.cvtColor(cv2.resize(image, (320, 240)), cv2.COLOR_GRAY2BGR)
            cv2.putText(
                tile, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1, cv2.LINE_AA
            )
            tiles.append(tile)
    if tiles:
        while len(tiles) % 3:
            tiles.append(np.zeros_like(tiles[0]))
        montage = np.vstack([np.hstack(tiles[i : i + 3]) for i in range(0, len(tiles), 3)])
        path = os.path.join(out_dir, 'taps_montage.png')
        _save_atomically(path, lambda temp: cv2.imwrite(temp, montage))
        written.append(path)
    return written


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='plot_dataset', description='Plot a tap data set (PNG files).'
    )
    parser.add_argument('file', help='data set (.h5)')
    parser.add_argument('--out-dir', default=None, help='output folder (default FILE_plots)')
    parser.add_argument(
        '--images',
        type=int,
        default=len(SHOWCASE),
        help=f'rendered tap frames (0..{len(SHOWCASE)}, default all)',
    )
    args = parser.parse_args(argv)
    try:
        data = load_dataset(args.file)
        if len(data) == 0:
            raise DatasetError(f'{args.file} holds no taps')
        out_dir = args.out_dir or os.path.splitext(args.file)[0] + '_plots'
        os.makedirs(out_dir, exist_ok=True)
        written = [os.path.join(out_dir, 'displacement_vs_position.png')]
        plot_position_curves(data, written[0])
        written += render_taps(data, out_dir, max(0, min(args.images, len(SHOWCASE))))
    except (DatasetError, OSError) as error:
        print(f'plot_dataset: error: {error}', file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
