"""The trust calibration (held-out taps' wrong answers per region and entropy) and its use
by the fused policy (ROS-free)."""

import numpy as np
import pytest
from mdn_perception.mixture import Mixture
from sequential_decision.ambiguity import AmbiguityMap, AmbiguityMapError
from sequential_decision.policies import MoveBounds, PolicySettings, decide
from sequential_decision.trust import TrustCalibration
from test_decision_policies import ridge_map, tap

BOUNDS = MoveBounds(-8.0, 8.0, -45.0, 45.0)
LEVELS = np.array([1.0, 2.0])


def held_out(bias_mm=4.0):
    """Taps on a ridge (LROC 1), all equally sure (0.4 mm, 2 deg): right where the truth is
    below 0, confidently wrong by ``bias_mm`` at 6.5-8.5 mm (the models' bias at their edge)."""
    truth = np.concatenate([np.linspace(-19.5, -0.5, 800), np.linspace(6.5, 8.5, 40)])
    estimate = np.where(truth > 5, truth - bias_mm, truth)  # predicted 2.5-4.5 mm
    n = len(truth)
    mixtures = {
        'position': Mixture(np.ones((n, 1)), estimate[:, None], np.full((n, 1), 0.4)),
        'orientation': Mixture(
            np.ones((n, 1)), np.zeros((n, 1)), np.full((n, 1), 2.0), period=180.0
        ),
        'curvature': Mixture(np.ones((n, 1)), np.ones((n, 1)), np.full((n, 1), 0.05)),
    }
    truths = {'position': truth, 'orientation': np.zeros(n), 'flat': np.zeros(n, bool)}
    return TrustCalibration.from_predictions(LEVELS, truths, mixtures)


def test_the_calibration_caps_thresholds_only_where_held_out_taps_were_confidently_wrong():
    trust = held_out()
    assert trust.n_taps == 840
    caps = trust.caps(0.01)['position']
    # Predicted -20..0 mm: always right; predicted 2.5..5 mm: always wrong at any entropy.
    level = 0
    right = [trust._region(1.0, p)[1] for p in (-7.0, -2.0)]
    wrong = trust._region(1.0, 3.0)[1]
    assert all(caps[level, b] >= 1.5 for b in right)
    assert caps[level, wrong] == -np.inf
    thresholds = {'position': 2.0, 'orientation': 4.5, 'curvature': 0.5}
    estimates = {e.name: e for e in _estimates(tap(3.0, 0.0, sigma_p=0.4, sigma_o=2.0))}
    capped, text = trust.trusted_thresholds(thresholds, estimates, 0.01)
    assert capped['position'] == -np.inf and 'position +2.5..+5.0 mm' in text
    assert capped['curvature'] == 0.5  # not calibrated: as set
    # A looser risk lets more through: caps never fall as the risk rises.
    assert np.all(trust.caps(0.5)['position'] >= caps)


def _estimates(record):
    from sequential_decision.policies import fuse

    return fuse([record]).estimates(full=False).values()


def test_fused_policy_retaps_a_sure_tap_in_a_region_with_wrong_history_and_not_elsewhere():
    ambiguity = ridge_map()
    ambiguity.trust = held_out()
    rng = np.random.default_rng(0)
    on = PolicySettings(policy='fused', trust_risk=0.01)
    off = PolicySettings(policy='fused', trust_risk=1.0)
    suspect = tap(3.0, 0.0, sigma_p=0.4, sigma_o=2.0)
    clean = tap(-4.0, 0.0, sigma_p=0.4, sigma_o=2.0)
    assert decide(off, [suspect], BOUNDS, rng, ambiguity).action == 'accept'
    verdict = decide(on, [suspect], BOUNDS, rng, ambiguity)
    assert verdict.action == 'retap' and 'held-out wrong share <= 1.0%' in verdict.reason
    accepted = decide(on, [clean], BOUNDS, rng, ambiguity)
    assert accepted.action == 'accept' and 'region LROC 1.00' in accepted.reason
    # Without a calibration in the map: the plain entropy rule.
    assert decide(on, [suspect], BOUNDS, rng, ridge_map()).action == 'accept'
    # The paper's rule ignores it.
    paper = PolicySettings(policy='paper', thresholds={'position': 1.5, 'orientation': 4.0})
    assert decide(paper, [suspect], BOUNDS, rng, ambiguity).action == 'accept'


def test_the_calibration_travels_in_the_map_file(tmp_path):
    ambiguity = ridge_map()
    ambiguity.trust = held_out()
    path = tmp_path / 'ambiguity.json'
    ambiguity.save(path)
    loaded = AmbiguityMap.load(path)
    for key in ('position', 'orientation'):
        np.testing.assert_array_equal(loaded.trust.accepted[key], ambiguity.trust.accepted[key])
        np.testing.assert_array_equal(loaded.trust.wrong[key], ambiguity.trust.wrong[key])
    caps = loaded.trust.caps(0.01)['position']
    np.testing.assert_array_equal(caps, ambiguity.trust.caps(0.01)['position'])
    ridge_map().save(path)
    assert AmbiguityMap.load(path).trust is None
    text = path.read_text()
    broken = text[:-1] + ', "trust": {"format": "tactile-trust/0"}}'
    path.write_text(broken)
    with pytest.raises(AmbiguityMapError, match='trust'):
        AmbiguityMap.load(path)


def test_settings_refuse_a_risk_outside_0_1():
    with pytest.raises(ValueError, match='trust_risk'):
        PolicySettings(trust_risk=1.5).validate()
    PolicySettings(trust_risk=0.0).validate()


def test_ambiguity_map_cli_writes_the_calibration_from_held_out_taps(tmp_path):
    from mdn_perception.model_file import save_model
    from mdn_perception.training import TrainConfig, train_model
    from sequential_decision.ambiguity_cli import main
    from tactile_common.dataset import DatasetWriter

    rng = np.random.default_rng(0)
    n = 300
    position, orientation = rng.uniform(-15, 15, n), rng.uniform(-90, 90, n)
    lroc = rng.choice([0.5, 1.0], n)
    x = np.stack([position / 15, np.cos(np.radians(2 * orientation)), lroc], axis=1)
    x = np.concatenate([x, rng.normal(0, 0.1, (n, 3))], axis=1).astype(np.float32)
    small = dict(hidden_layers=1, units=8, epochs=2, patience=2, seed=1)
    for name, y in (('position', position), ('orientation', orientation), ('curvature', lroc)):
        model, _ = train_model(TrainConfig(kind='mdn', components=2, **small), x, y, name, False)
        save_model(model, tmp_path / f'{name}.pt')
    paths = {}
    for split in ('train', 'held_out'):
        paths[split] = tmp_path / f'{split}.h5'
        with DatasetWriter(str(paths[split]), n_markers=x.shape[1] // 2) as writer:
            writer.append(x, position, orientation, lroc, np.ones(n), np.ones(n, bool))
            writer.finish()
    out = tmp_path / 'ambiguity.json'
    args = ['--models', str(tmp_path), '--data', str(paths['train']), '--out', str(out)]
    assert main([*args, '--held-out', str(paths['held_out'])]) == 0
    trust = AmbiguityMap.load(out).trust
    assert trust is not None and trust.n_taps == n
    assert main(args) == 0
    assert AmbiguityMap.load(out).trust is None
