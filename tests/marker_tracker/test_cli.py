"""The detect tool on a realistic snapshot, as a person tuning a sensor runs it."""

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
from marker_tracker.detect_cli import main
from marker_tracker.synthetic import realistic_frame

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))


@pytest.fixture
def snapshot(tmp_path):
    image, truth = realistic_frame(rng=np.random.default_rng(11))
    path = tmp_path / 'tactip.png'
    cv2.imwrite(
        str(path), cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    )  # colour file: converted to gray
    return path, truth


def test_json_centres_in_canonical_order_and_annotated_image(snapshot, tmp_path, capsys):
    path, truth = snapshot
    out = tmp_path / 'annotated.png'
    assert main([str(path), '--markers', '127', '--json', '--out', str(out)]) == 0
    captured = capsys.readouterr()
    centres = np.array(json.loads(captured.out))
    assert centres.shape == (127, 2)
    np.testing.assert_allclose(centres, truth, atol=0.5)  # same index = same pin
    assert '127 markers found' in captured.err
    annotated = cv2.imread(str(out))
    assert annotated is not None and annotated.shape == (480, 640, 3)


def test_count_mismatch_and_bad_input_exit_codes(snapshot, tmp_path, capsys):
    path, _ = snapshot
    assert main([str(path), '--markers', '331']) == 1
    assert 'expected 331' in capsys.readouterr().out
    assert main([str(tmp_path / 'missing.png')]) == 2
    (tmp_path / 'junk.png').write_bytes(b'not an image')
    assert main([str(tmp_path / 'junk.png')]) == 2
    assert main([str(path), '--block-size', '30']) == 2
    assert 'block_size' in capsys.readouterr().err


def test_installed_executable(snapshot):
    path, _ = snapshot
    exe = os.path.join(ROOT, 'install', 'marker_tracker', 'lib', 'marker_tracker', 'detect')
    command = [exe] if os.path.exists(exe) else [sys.executable, '-m', 'marker_tracker.detect_cli']
    result = subprocess.run(
        command + [str(path), '--threshold', '8'], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('127 markers found')


def test_images_to_dataset_is_installed():
    exe = os.path.join(
        ROOT, 'install', 'marker_tracker', 'lib', 'marker_tracker', 'images_to_dataset'
    )
    command = (
        [exe]
        if os.path.exists(exe)
        else [sys.executable, '-m', 'marker_tracker.images_to_dataset']
    )
    result = subprocess.run(command + ['--help'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and '--image-column' in result.stdout
