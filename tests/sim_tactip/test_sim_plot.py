"""plot_dataset writes readable PNGs, and refuses files that are not complete data sets."""

import os

import cv2

from sim_tactip import generate_dataset, plot_dataset


def test_plots_of_a_generated_dataset(tmp_path, capsys):
    data = tmp_path / 'small.h5'
    assert (
        generate_dataset.main(
            ['--stimuli', '1,5,9', '--taps-per-stimulus', '120', '--out', str(data), '--quiet']
        )
        == 0
    )
    out = tmp_path / 'plots'
    assert plot_dataset.main([str(data), '--out-dir', str(out)]) == 0
    written = capsys.readouterr().out.split()
    names = sorted(os.listdir(out))
    assert 'displacement_vs_position.png' in names and 'taps_montage.png' in names
    assert len([n for n in names if n.startswith('tap_')]) == len(plot_dataset.SHOWCASE)
    assert all(os.path.basename(p) in names for p in written if p.endswith('.png'))
    curves = cv2.imread(str(out / 'displacement_vs_position.png'))
    assert curves is not None and curves.shape[0] > 300
    frame = cv2.imread(str(out / names[-1]), cv2.IMREAD_GRAYSCALE)
    assert frame is not None


def test_plot_refuses_bad_files(tmp_path, capsys):
    assert plot_dataset.main([str(tmp_path / 'missing.h5')]) == 2
    broken = tmp_path / 'broken.h5'
    broken.write_bytes(b'not a data set')
    assert plot_dataset.main([str(broken)]) == 2
    assert 'error' in capsys.readouterr().err
