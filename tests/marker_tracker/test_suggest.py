"""detect --suggest: a detector configuration from a reference frame that is not the sim's."""

import cv2
import numpy as np
import pytest
from marker_tracker.detect_cli import main
from marker_tracker.detection import (
    DetectorConfig,
    MarkerDetector,
    load_detector_config,
    save_detector_config,
)
from marker_tracker.suggest import SuggestError, suggest_config
from marker_tracker.synthetic import binary_frame, colour_rig_frame
from scipy.spatial import cKDTree

FRAMES = {
    'colour 640x480, glare and rim spots, 127': lambda: (colour_rig_frame(127, rim_blobs=3), 127),
    'binary 256x256, 127': lambda: (binary_frame(127, rim_blobs=3), 127),
    'binary 256x256, 331': lambda: (binary_frame(331, rim_blobs=8), 331),
}


@pytest.mark.parametrize('name', list(FRAMES))
def test_suggested_configuration_finds_exactly_the_pins(name, tmp_path, capsys):
    (image, truth), n = FRAMES[name]()
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    assert len(MarkerDetector(DetectorConfig(downscale=1)).detect(grey)) > n  # rim blobs
    path, config_path = tmp_path / 'init.png', tmp_path / 'cfg.yaml'
    cv2.imwrite(str(path), image)
    assert (
        main([str(path), '--markers', str(n), '--suggest', '--write-config', str(config_path)])
        == 0
    )
    printed = capsys.readouterr().out
    assert 'mask_radius:' in printed and f'{n} of {n} markers found' in printed
    config = load_detector_config(config_path)
    assert config.mask_radius > 0 and config.crop is not None
    if image.ndim == 2:
        assert config.blur_sigma == 0.0 and config.downscale == 1  # binary, small markers
    found = MarkerDetector(config).detect(grey)
    assert len(found) == n
    distance, _ = cKDTree(truth).query(found)
    assert distance.max() < 1.0 and distance.mean() < 0.3
    assert main([str(path), '--markers', str(n), '--detector', str(config_path)]) == 0


def test_dark_markers_on_a_bright_background_are_found_inverted():
    image, truth = binary_frame(127, rim_blobs=0)
    suggestion = suggest_config(255 - image, 127)
    assert suggestion.config.invert and suggestion.found == 127


def test_a_frame_without_the_lattice_is_refused_with_the_reason(tmp_path, capsys):
    noise = np.random.default_rng(0).integers(0, 256, (256, 256), dtype=np.uint8)
    with pytest.raises(SuggestError, match='no threshold gives a 127-marker lattice'):
        suggest_config(noise, 127)
    path = tmp_path / 'noise.png'
    cv2.imwrite(str(path), noise)
    assert main([str(path), '--markers', '127', '--suggest']) == 1
    assert 'no threshold gives' in capsys.readouterr().err


def test_configuration_files_round_trip_and_bad_ones_are_named(tmp_path):
    config = DetectorConfig(crop=(1, 2, 100, 90), mask_center=(50.5, 45.0), mask_radius=0.9)
    path = tmp_path / 'cfg.yaml'
    save_detector_config(config, path, comment='test')
    assert load_detector_config(path) == config
    for text, reason in [
        ('threshold: [1, 2]\n', 'must be a number'),
        ('thresh: 5\n', 'unknown key'),
        ('block_size: 4\n', 'block_size must be an odd number'),
        ('- 1\n', 'must be a mapping'),
        ('a: [\n', 'not valid YAML'),
    ]:
        path.write_text(text)
        with pytest.raises(ValueError, match=reason):
            load_detector_config(path)
    with pytest.raises(ValueError, match='cannot read'):
        load_detector_config(tmp_path / 'missing.yaml')
