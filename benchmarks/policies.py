"""The decision policies on the same seeded episodes: taps per episode against accepted error.

    .venv/bin/python benchmarks/policies.py [--episodes 500] [--seed 1] [--seeds 2]
        [--models models] [--live 10]

Runs the ROS-free loop (``decision_core.EpisodeRunner`` with the simulated
TacTip's fast path and the trained models, no ROS) on the same episodes for
every policy: a random stimulus 1-9 (9 is flat: nothing to localise), a
random start offset (+/-15 mm across the ridge, +/-90 deg). First it draws the
paper's curve (single-tap RMS error and rejection against the entropy
threshold, on a fresh simulated test set) and takes the thresholds it
recommends (the loosest whose accepted-tap RMS meets 0.7 mm and 3 deg). Then
each policy runs at those thresholds plus offsets (fused and active also plus
the 0.5 nat Huber gap), which traces its curve of accepted RMS error
(position, orientation) against taps per episode, with the give-up rate, the
flat calls and the share of episodes ending in a correct answer (within 1 mm
and 5 deg, or a flat stimulus called flat). Policies: ``paper`` (the paper's
rule, no flat outcome: the baseline), ``paper+flat``, ``fused``,
``fused+flat``, ``active+flat`` (these as before the trust calibration: re-taps
+/-5 mm, trusted range 12 mm), ``fused+trust`` and ``active+trust`` (trust
calibrated on a fresh simulated held-out set, ``--calibration-seed``, re-taps
+/-8 mm towards the crest: the node's defaults), and once per seed the node's
default setting as it is (``PolicySettings()``, its own thresholds). The active
policies and the calibration need the models' ambiguity map.

Compared, per seed: at the paper policy's accepted accuracy, the fewest taps
per episode each policy needs; at the paper policy's taps per episode, the
lowest error each reaches; and active against fused at equal error. The
active policy's decision time (``decide`` inside the runner) is measured.
Writes a PNG of the curves (``--plot``, default docs/figures/policies.png).

``--live N`` also brings up the simulated graph (tactile_ws/up.sh --sim with
the models) and runs N episodes through it with the ``episodes`` CLI for the
latency figures.

Needs trained models (``tactile_ws/demo.sh`` trains them into models/, with the map).
Prints readable figures, then one JSON line.
"""

import os

for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _package in ('mdn_perception', 'sequential_decision', 'sim_tactip', 'tactile_common'):
    sys.path.insert(0, str(ROOT / 'src' / _package))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from mdn_perception.data import FLAT_STIMULUS  # noqa: E402
from mdn_perception.evaluation import rejection_curve, rejection_for_target  # noqa: E402
from mdn_perception.mixture import difference  # noqa: E402
from sequential_decision.ambiguity import AmbiguityMap, AmbiguityMapError  # noqa: E402
from sequential_decision.ambiguity_cli import load_models  # noqa: E402
from sequential_decision.decision_core import EpisodeRunner, SendTap, Timeouts  # noqa: E402
from sequential_decision.episode_metrics import (  # noqa: E402
    EpisodeResult,
    label_truth,
    summarise,
    summary_lines,
)
from sequential_decision.fusion import on_episode_circle  # noqa: E402
from sequential_decision.policies import HUBER_GAP, PolicySettings  # noqa: E402
from sequential_decision.trust import TrustCalibration  # noqa: E402
from sim_tactip.sim import MAX_POSITION_MM, TacTipSim  # noqa: E402
from tactile_common.plate import N_STIMULI, Plate  # noqa: E402
from tactile_common.tap_targets import Pose2D, TargetLimits  # noqa: E402
from tqdm import tqdm  # noqa: E402

torch.set_num_threads(1)

GOALS = {'position': 0.7, 'orientation': 3.0}  # RMS, mm and deg
QUANTITIES = ('position', 'orientation')
THRESHOLDS = np.round(np.arange(-3.0, 5.01, 0.25), 2)
#: Offsets (nats) added to the recommended thresholds: each policy's curve.
OFFSETS = (-1.5, -1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5)
#: The rules before the trust calibration: re-taps +/-5 mm, trusted range 12 mm, no trust.
UNCALIBRATED = {'region_mm': 5.0, 'trusted_range_mm': 12.0, 'trust_risk': 1.0}
#: name -> the PolicySettings fields that make it (besides the thresholds); the rest are the
#: node's defaults (PolicySettings()).
POLICY_RUNS = {
    'paper': {'policy': 'paper', 'flat_outcome': False, **UNCALIBRATED},
    'paper+flat': {'policy': 'paper', 'flat_outcome': True, **UNCALIBRATED},
    'fused': {'policy': 'fused', 'flat_outcome': False, **UNCALIBRATED},
    'fused+flat': {'policy': 'fused', 'flat_outcome': True, **UNCALIBRATED},
    # The node's default: trust calibrated on held-out taps, re-taps +/-8 mm towards the crest.
    'fused+trust': {'policy': 'fused'},
    'active+flat': {'policy': 'active', 'flat_outcome': True, **UNCALIBRATED},
    'active+trust': {'policy': 'active', 'active_region_mm': 8.0},
}
#: The issue's wrong-answer goal for the best setting (besides >= 30 % fewer taps than paper
#: at no worse accepted RMS).
GOAL_WRONG, GOAL_GIVE_UP = 0.01, 0.05
#: The held-out calibration taps span the training range (demo.sh: +/-20 mm).
CALIBRATION_RANGE_MM = MAX_POSITION_MM
#: The node's defaults (PolicySettings(), its thresholds too), run once per seed.
DEFAULT_RUN = 'node default'
WORKSPACE = (-0.33, 0.33, -0.10, 0.10)
YAW = (-np.pi / 2, np.pi / 2)
RMS_KEYS = {'position': 'position_rms_mm', 'orientation': 'orientation_rms_deg'}
#: The figures each setting reports in the JSON (the last line's shape).
REPORTED = (
    'threshold_offset',
    'taps_per_episode',
    'taps_per_decision',
    'give_up_rate',
    'position_rms_mm',
    'orientation_rms_deg',
    'ridges_called_flat',
    'flat_called_correctly',
    'flat_localised',
    'wrong_accepted',
    'correct_rate',
)


class SimulatedRig:
    """Taps on the simulated plate, predicted by the trained models: the loop without ROS.

    ``first_taps`` holds each episode's first tap (at its start, the same for every
    policy), simulated and predicted once as a batch; later taps are simulated one by one.
    """

    def __init__(self, models: dict, plate: Plate, seed: int):
        self.models = models
        self.plate = plate
        self.sim = TacTipSim(seed=seed)
        self.tap_id = 0
        self.first_taps: dict = {}

    def prepare_first_taps(self, starts: list) -> None:
        labels = [self.plate.label(s.x, s.theta) for s in starts]
        stimuli = np.array([label.stimulus for label in labels])
        x = np.zeros((len(starts), self.sim.skin.reference.size), dtype=np.float32)
        for k in np.unique(stimuli):
            rows = np.flatnonzero(stimuli == k)
            x[rows], _ = self.sim.tap_batch(
                int(k),
                [labels[i].position_mm for i in rows],
                [labels[i].orientation_deg for i in rows],
                depth_mm=4.0,
            )
        predicted = {
            q: on_episode_circle(q, m.predict(x), m.label_period) for q, m in self.models.items()
        }
        self.first_taps = {
            start: {q: m[i] for q, m in predicted.items()} for i, start in enumerate(starts)
        }

    def observe(self, pose: Pose2D) -> np.ndarray:
        label = self.plate.label(pose.x, pose.theta)
        if abs(label.position_mm) <= MAX_POSITION_MM:
            displacement, _ = self.sim.tap_batch(
                label.stimulus, [label.position_mm], [label.orientation_deg], depth_mm=4.0
            )
            return displacement[0]
        # Beyond the fast path's profile: the pose path, as the sim camera renders it.
        surface = self.plate.surface_z
        self.sim.set_pose(pose.x, pose.y, surface - 0.004, pose.theta)
        frames = [self.sim.marker_positions() for _ in range(self.sim.noise.frames)]
        return (np.mean(frames, axis=0) - self.sim.reference_positions()).ravel()

    def predict(self, displacement: np.ndarray) -> dict:
        x = np.asarray(displacement, dtype=np.float32)[None, :]
        return {
            q: on_episode_circle(q, m.predict(x), m.label_period) for q, m in self.models.items()
        }

    def tap(self, send: SendTap, start: Pose2D) -> dict:
        if send.move == (0.0, 0.0) and start in self.first_taps:
            return self.first_taps[start]
        return self.predict(self.observe(send.pose))

    def close(self):
        self.sim.close()


def run_episode(rig: SimulatedRig, runner: EpisodeRunner, decide_s: list) -> EpisodeRunner:
    """Drive one runner to its end: each SendTap becomes a tap, an id and a prediction;
    the time of each decision (the runner's ``decide`` on the prediction: wall and this
    process's CPU seconds, the latter less disturbed by a loaded machine) goes to
    ``decide_s``."""
    actions = runner.begin()
    while not runner.done:
        (send,) = [a for a in actions if isinstance(a, SendTap)]
        rig.tap_id += 1
        mixtures = rig.tap(send, runner.start)
        runner.on_tap_id(rig.tap_id)
        started, cpu = time.perf_counter(), time.process_time()
        runner.on_prediction(rig.tap_id, mixtures)
        decide_s.append((time.perf_counter() - started, time.process_time() - cpu))
        actions = runner.on_tap_result(True, rig.tap_id, '')
    return runner


def episode_starts(plate: Plate, n: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    starts = []
    for _ in range(n):
        stimulus = int(rng.integers(1, N_STIMULI + 1))
        x = plate.crest_x(stimulus) + rng.uniform(-15.0, 15.0) * 1e-3
        starts.append(Pose2D(x, 0.0, np.radians(rng.uniform(-90.0, 90.0))))
    return starts


def run_policy(rig, starts, settings, ambiguity, seed, label) -> dict:
    limits = TargetLimits(
        WORKSPACE, YAW, tuple(rig.plate.block(k) for k in range(1, N_STIMULI + 1))
    )
    results, decide_s = [], []
    for index, start in enumerate(tqdm(starts, desc=label, leave=False, unit='ep')):
        runner = EpisodeRunner(
            index,
            start,
            lambda: settings,
            limits,
            Timeouts(),
            np.random.default_rng([seed, index]),
            ambiguity,
        )
        run_episode(rig, runner, decide_s)
        outcome = runner.outcome
        results.append(
            EpisodeResult(
                accepted=outcome.accepted,
                n_taps=len(outcome.tap_ids),
                truth=label_truth(rig.plate.label(start.x, start.theta)),
                estimate={q: e.mode for q, e in outcome.estimates.items()},
                reason=outcome.reason,
                outcome=outcome.outcome,
            )
        )
    wall, cpu = (np.asarray(decide_s) * 1e3).T
    return {
        **summarise(results),
        'decision_ms': {
            'p50': round(float(np.percentile(wall, 50)), 2),
            'p99': round(float(np.percentile(wall, 99)), 2),
            'max': round(float(wall.max()), 2),
            'cpu_p50': round(float(np.percentile(cpu, 50)), 2),
            'cpu_p99': round(float(np.percentile(cpu, 99)), 2),
        },
    }


def paper_curve(rig: SimulatedRig, taps_per_stimulus: int, seed: int) -> dict:
    """Single taps of a fresh test set: each quantity's (error, entropy) arrays."""
    rng = np.random.default_rng(seed)
    errors = {q: [] for q in QUANTITIES}
    entropies = {q: [] for q in QUANTITIES}
    for stimulus in range(1, N_STIMULI + 1):
        position = rng.uniform(-15.0, 15.0, taps_per_stimulus)
        orientation = rng.uniform(-90.0, 90.0, taps_per_stimulus)
        x, _ = rig.sim.tap_batch(stimulus, position, orientation, depth_mm=4.0)
        for q, truth in (('position', position), ('orientation', orientation)):
            mixture = on_episode_circle(q, rig.models[q].predict(x), rig.models[q].label_period)
            errors[q].append(difference(mixture.mode(), truth, mixture.period))
            entropies[q].append(mixture.entropy())
    return {q: (np.concatenate(errors[q]), np.concatenate(entropies[q])) for q in QUANTITIES}


def held_out_calibration(models, plate: Plate, taps_per_stimulus: int, seed: int):
    """The trust calibration on a fresh simulated set (its own seed: neither the training
    set's, the episodes' nor the curve's), over the training range (+/-20 mm, +/-90 deg)."""
    sim = TacTipSim(seed=seed)
    rng = np.random.default_rng(seed)
    rows = {'x': [], 'position': [], 'orientation': [], 'flat': []}
    for stimulus in range(1, N_STIMULI + 1):
        position = rng.uniform(-CALIBRATION_RANGE_MM, CALIBRATION_RANGE_MM, taps_per_stimulus)
        orientation = rng.uniform(-90.0, 90.0, taps_per_stimulus)
        x, _ = sim.tap_batch(stimulus, position, orientation, depth_mm=4.0)
        rows['x'].append(x)
        rows['position'].append(position)
        rows['orientation'].append(orientation)
        rows['flat'].append(np.full(taps_per_stimulus, stimulus == FLAT_STIMULUS))
    sim.close()
    data = {k: np.concatenate(v) for k, v in rows.items()}
    levels = np.array(sorted(plate.lroc(k) for k in range(1, N_STIMULI + 1)))
    return TrustCalibration.from_models(models, data.pop('x').astype(np.float32), levels, data)


def recommended(error, entropy, goal) -> float:
    """The loosest threshold meeting the goal; else the most accurate rejecting <= 50 %."""
    target = rejection_for_target(error, entropy, goal)
    if target.reached:
        return float(target.threshold)
    curve = rejection_curve(error, entropy, THRESHOLDS)
    usable = [(r, t) for t, r, x in zip(*curve.as_dict().values(), strict=True) if x <= 0.5]
    return float(min(usable)[1]) if usable else float(THRESHOLDS[-1])


def no_worse(candidate: dict, reference: dict) -> bool:
    """Both accepted RMS errors at or below the reference's (rounded as reported)."""
    for key in RMS_KEYS.values():
        a, b = candidate[key], reference[key]
        if a is None or (b is not None and a > b):
            return False
    return True


def fewest_taps(rows: list, reference: dict) -> dict | None:
    """The setting with the fewest taps per episode among those no worse than ``reference``."""
    matching = [row for row in rows if no_worse(row, reference)]
    return min(matching, key=lambda r: r['taps_per_episode']) if matching else None


def most_accurate(rows: list, taps: float) -> dict | None:
    """The setting with the lowest error (the larger of the two RMS over the goal) among
    those taking at most ``taps`` per episode."""
    matching = [r for r in rows if r['taps_per_episode'] <= taps and r['position_rms_mm']]
    return (
        min(matching, key=lambda r: max(r[k] / GOALS[q] for q, k in RMS_KEYS.items()))
        if matching
        else None
    )


def saving(candidate: dict | None, reference: dict | None) -> float | None:
    """The fraction of the reference's taps per episode the candidate saves."""
    if not candidate or not reference:
        return None
    return round(1.0 - candidate['taps_per_episode'] / reference['taps_per_episode'], 3)


def meets_goal(row: dict | None, paper: dict) -> bool:
    """The issue's goal: >= 30 % fewer taps than paper at no worse accepted RMS, <= 1 % of
    the localised decisions wrong, <= 5 % give-ups, no ridge called flat."""
    return bool(
        row
        and no_worse(row, paper)
        and saving(row, paper) >= 0.30
        and row['wrong_accepted'] is not None
        and row['wrong_accepted'] <= GOAL_WRONG
        and row['give_up_rate'] <= GOAL_GIVE_UP
        and row['ridges_called_flat'] == 0
    )


def settings_for(name: str, thresholds: dict, offset: float) -> PolicySettings:
    return PolicySettings(
        thresholds={q: v + offset for q, v in thresholds.items()},
        fused_thresholds={q: v + HUBER_GAP + offset for q, v in thresholds.items()},
        **POLICY_RUNS[name],
    )


def reported(row: dict | None) -> dict | None:
    return None if row is None else {key: row[key] for key in REPORTED}


def run_seed(models, plate, ambiguity, thresholds, episodes, seed, names, offsets) -> dict:
    """The named policies' sweeps on one seed's episodes: name -> list of rows."""
    rig = SimulatedRig(models, plate, seed=seed + 100)
    starts = episode_starts(plate, episodes, seed)
    rig.prepare_first_taps(starts)
    sweeps = {}
    for name in names:
        if POLICY_RUNS[name]['policy'] == 'active' and ambiguity is None:
            continue
        sweeps[name] = [
            {
                'threshold_offset': offset,
                **run_policy(
                    rig,
                    starts,
                    settings_for(name, thresholds, offset),
                    ambiguity,
                    seed,
                    f'seed {seed} {name} {offset:+.2f}',
                ),
            }
            for offset in offsets
        ]
    default = run_policy(rig, starts, PolicySettings(), ambiguity, seed, f'seed {seed} default')
    sweeps[DEFAULT_RUN] = [{'threshold_offset': 0.0, **default}]
    rig.close()
    return sweeps


def compare(sweeps: dict) -> dict:
    """One seed's comparisons: at the paper policy's accuracy and taps, active vs fused."""
    paper = next(r for r in sweeps['paper'] if r['threshold_offset'] == 0.0)
    at_error = {name: fewest_taps(rows, paper) for name, rows in sweeps.items()}
    at_taps = {
        name: most_accurate(rows, paper['taps_per_episode']) for name, rows in sweeps.items()
    }
    meeting = [
        (name, row)
        for name, rows in sweeps.items()
        for row in rows
        if name != 'paper' and meets_goal(row, paper)
    ]
    best = min(meeting, key=lambda pair: pair[1]['taps_per_episode'], default=(None, None))
    result = {
        'paper': reported(paper),
        'meeting_goal': [(name, row['threshold_offset']) for name, row in meeting],
        'best_meeting_goal': {'name': best[0], **(reported(best[1]) or {})},
        'node_default': reported(sweeps[DEFAULT_RUN][0]),
        'node_default_meets_goal': meets_goal(sweeps[DEFAULT_RUN][0], paper),
        'at_paper_error': {name: reported(row) for name, row in at_error.items()},
        'at_paper_error_fewer_taps_than_paper': {
            name: saving(row, paper) for name, row in at_error.items()
        },
        'at_paper_taps': {name: reported(row) for name, row in at_taps.items()},
    }
    for active_name, fused_name, key in (
        ('active+flat', 'fused+flat', 'active_vs_fused'),
        ('active+trust', 'fused+trust', 'active_vs_fused_trust'),
    ):
        if active_name not in sweeps or fused_name not in sweeps:
            continue
        # At equal error: for each fused setting, the active setting no worse than it.
        pairs = []
        for fused in sweeps[fused_name]:
            active = fewest_taps(sweeps[active_name], fused)
            pairs.append(
                {
                    'fused_offset': fused['threshold_offset'],
                    'active_offset': active and active['threshold_offset'],
                    'fewer_taps': saving(active, fused),
                }
            )
        result[f'{key}_at_equal_error'] = pairs
        result[f'{key}_at_paper_error'] = saving(at_error[active_name], at_error[fused_name])
    return result


def plot(path: Path, per_seed: dict, paper_refs: dict) -> None:
    """Accepted RMS (position, orientation) against taps per episode, one line per policy
    and seed."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    colours = dict(
        zip(POLICY_RUNS, plt.rcParams['axes.prop_cycle'].by_key()['color'], strict=False)
    )
    for (seed, sweeps), style in zip(per_seed.items(), ('-', '--', ':', '-.'), strict=False):
        for name, rows in sweeps.items():
            for axis, key in zip(axes, RMS_KEYS.values(), strict=True):
                taps = [r['taps_per_episode'] for r in rows if r[key] is not None]
                rms = [r[key] for r in rows if r[key] is not None]
                axis.plot(
                    taps,
                    rms,
                    style,
                    marker='o',
                    ms=3,
                    color=colours.get(name, 'k'),
                    label=f'{name} (seed {seed})',
                )
        for axis, key in zip(axes, RMS_KEYS.values(), strict=True):
            ref = paper_refs[seed]
            axis.plot(ref['taps_per_episode'], ref[key], 'k*', ms=10)
    for axis, (q, unit) in zip(axes, (('position', 'mm'), ('orientation', 'deg')), strict=True):
        axis.set_xlabel('taps per episode')
        axis.set_ylabel(f'accepted {q} RMS error ({unit})')
        axis.axhline(GOALS[q], color='grey', lw=0.8)
        axis.grid(alpha=0.3)
    axes[0].set_ylim(0, 2.0)
    axes[1].set_ylim(0, 8.0)
    axes[1].legend(fontsize=6, ncol=2)
    figure.suptitle('policies: threshold sweeps (star: the paper rule at its thresholds)')
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)


@contextlib.contextmanager
def simulated_graph(models_dir: Path):
    """The whole simulated graph (up.sh --sim) with the models and the demo's tap settings,
    stopped with down.sh on leaving; RuntimeError if it does not come up."""
    with tempfile.TemporaryDirectory() as folder:
        params = Path(folder) / 'graph.yaml'
        params.write_text(
            (ROOT / 'tactile_ws/params/graph.yaml').read_text() + graph_model_params(models_dir)
        )
        up = subprocess.run(
            ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--params', str(params)],
            capture_output=True,
            text=True,
        )
        try:
            if up.returncode != 0:
                raise RuntimeError(f'up.sh failed:\n{up.stdout}\n{up.stderr}')
            yield
        finally:
            subprocess.run(['bash', str(ROOT / 'tactile_ws/down.sh')], capture_output=True)


def live_latency(models_dir: Path, episodes: int) -> dict:
    """N episodes through the whole simulated graph; the episodes CLI's JSON."""
    with simulated_graph(models_dir):
        run = subprocess.run(
            [
                'bash',
                '-c',
                f'source {ROOT}/tactile_ws/env.sh && '
                f'ros2 run sequential_decision episodes --count {episodes}',
            ],
            capture_output=True,
            text=True,
        )
    print(run.stdout[-3000:])
    return json.loads(run.stdout.strip().splitlines()[-1])


#: The demo's tap settings: the bridge's fastest moves, and 0.5 s at depth for the tracker's
#: 5 frames so a loaded machine's slower camera still makes them (tactile_ws/demo.sh).
LIVE_NODE_PARAMS = {
    'bridge': {'travel_speed': 0.05, 'tap_speed': 0.02, 'dwell': 0.5},
    'tracker': {'tap_window_s': 0.5},
}


def graph_model_params(models_dir: Path) -> str:
    """Parameter-file lines: the predictor and the decision node use the models, the
    controller a free port (another graph on this machine may hold 5000), and the demo's
    tap settings."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        port = probe.getsockname()[1]
    nodes = {
        'predictor': {'models': models_dir},
        'decision': {'ambiguity_map': models_dir / 'ambiguity.json'},
        'sim_controller': {'port': port},
        'bridge': {'port': port, **LIVE_NODE_PARAMS['bridge']},
        'tracker': LIVE_NODE_PARAMS['tracker'],
    }
    return ''.join(
        f'{node}:\n  ros__parameters:\n'
        + ''.join(f'    {name}: {value}\n' for name, value in values.items())
        for node, values in nodes.items()
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--episodes', type=int, default=500)
    parser.add_argument('--models', default=str(ROOT / 'models'))
    parser.add_argument('--seed', type=int, default=1, help='the first seed')
    parser.add_argument('--seeds', type=int, default=2, help='seeds, from --seed on')
    parser.add_argument('--curve-taps', type=int, default=300, help='test taps per stimulus')
    parser.add_argument('--plot', default=str(ROOT / 'docs/figures/policies.png'))
    parser.add_argument(
        '--policies',
        nargs='+',
        choices=tuple(POLICY_RUNS),
        default=tuple(POLICY_RUNS),
        help='which to run (paper, the baseline, always runs)',
    )
    parser.add_argument('--live', type=int, default=0, help='episodes through the live graph')
    parser.add_argument(
        '--calibration-seed', type=int, default=7, help='seed of the held-out calibration set'
    )
    parser.add_argument(
        '--curve-seed', type=int, help="the paper curve's test set (default: --seed + 200)"
    )
    parser.add_argument(
        '--offsets',
        type=float,
        nargs='+',
        default=OFFSETS,
        help='threshold offsets (nats) each policy runs at; 0 is always run',
    )
    parser.add_argument(
        '--calibration-taps', type=int, default=1000, help='held-out taps per stimulus'
    )
    args = parser.parse_args(argv)
    models_dir = Path(args.models).resolve()
    models = load_models(models_dir)
    missing = [q for q in (*QUANTITIES, 'curvature') if q not in models]
    if missing:
        print(f'policies: no {", ".join(missing)} model in {models_dir}', file=sys.stderr)
        return 1
    plate = Plate.load()
    started = time.monotonic()
    curve_seed = args.seed + 200 if args.curve_seed is None else args.curve_seed
    rig = SimulatedRig(models, plate, seed=curve_seed)
    single = paper_curve(rig, args.curve_taps, seed=curve_seed)
    rig.close()
    chosen = {q: recommended(*single[q], GOALS[q]) for q in QUANTITIES}
    curves = {q: rejection_curve(*single[q], THRESHOLDS) for q in QUANTITIES}
    print('== the paper policy curve (single taps, simulated test set):')
    for q, unit in (('position', 'mm'), ('orientation', 'deg')):
        print(f'  {q}: threshold (nats) -> RMS ({unit}), rejected; recommended {chosen[q]:+.2f}')
        for threshold, rms, rejected in list(zip(*curves[q].as_dict().values(), strict=True))[::2]:
            print(f'    {threshold:+5.2f} -> {rms:6.2f}  {rejected:6.1%}')
    try:
        ambiguity = AmbiguityMap.load(models_dir / 'ambiguity.json')
    except AmbiguityMapError as error:
        print(f'  ({error}; the active policy is not run)')
        ambiguity = None
    if ambiguity is not None:
        ambiguity.trust = held_out_calibration(
            models, plate, args.calibration_taps, args.calibration_seed
        )
        print(
            f'== trust calibrated on {ambiguity.trust.n_taps} fresh simulated taps '
            f'(seed {args.calibration_seed}, +/-{CALIBRATION_RANGE_MM:g} mm)'
        )
    thresholds = {**chosen, 'curvature': 0.0}
    names = ['paper', *(n for n in args.policies if n != 'paper')]
    seeds = list(range(args.seed, args.seed + args.seeds))
    offsets = sorted({0.0, *args.offsets})
    per_seed = {
        seed: run_seed(models, plate, ambiguity, thresholds, args.episodes, seed, names, offsets)
        for seed in seeds
    }
    elapsed = time.monotonic() - started
    comparisons = {seed: compare(sweeps) for seed, sweeps in per_seed.items()}

    print(f'\n== {args.episodes} seeded episodes per setting, seeds {seeds} ({elapsed:.0f} s)')
    for seed, sweeps in per_seed.items():
        print(
            f'-- seed {seed}: offset: taps/episode, give-ups, RMS mm / deg, ridges called flat,'
            ' flat called flat, wrong accepted, correct answers, decision ms p50/p99 wall (CPU)'
        )
        for name, rows in sweeps.items():
            print(f'  {name}')
            for r in rows:
                print(
                    f"    {r['threshold_offset']:+5.2f}: {r['taps_per_episode']:.2f} taps, "
                    f"{r['give_up_rate']:.1%}, {r['position_rms_mm']} / "
                    f"{r['orientation_rms_deg']}, {r['ridges_called_flat']:.1%}, "
                    f"{r['flat_called_correctly']:.1%}, {r['wrong_accepted']:.1%}, "
                    f"{r['correct_rate']:.1%}, {r['decision_ms']['p50']:.2f}/"
                    f"{r['decision_ms']['p99']:.2f} (CPU {r['decision_ms']['cpu_p50']:.2f}/"
                    f"{r['decision_ms']['cpu_p99']:.2f})"
                )
    first = per_seed[seeds[0]]
    paper = next(r for r in first['paper'] if r['threshold_offset'] == 0.0)
    print(f"\n== the paper rule at its thresholds, seed {seeds[0]}:")
    for line in summary_lines(paper):
        print(f'      {line}')
    goals = {}
    for seed, result in comparisons.items():
        print(f'\n== seed {seed}: at the paper policy\'s accuracy, the fewest taps per episode')
        for name, row in result['at_paper_error'].items():
            saved = result['at_paper_error_fewer_taps_than_paper'][name]
            print(f'  {name}: {row} -> {saved} fewer taps per episode than paper')
        print(f'== seed {seed}: at the paper policy\'s taps per episode, the lowest error')
        for name, row in result['at_paper_taps'].items():
            print(f'  {name}: {row}')
        for key in ('active_vs_fused', 'active_vs_fused_trust'):
            if f'{key}_at_equal_error' in result:
                print(f'== seed {seed}: {key} at equal error (fewer taps)')
                for pair in result[f'{key}_at_equal_error']:
                    print(f'  {pair}')
        print(f"== seed {seed}: the node's default setting: {result['node_default']}")
        print(
            f"   meets the goal: {result['node_default_meets_goal']}; best setting meeting it: "
            f"{result['best_meeting_goal']}"
        )
        best = {
            name: row for name, row in result['at_paper_error'].items() if row and name != 'paper'
        }
        top = min(best.values(), key=lambda r: r['taps_per_episode']) if best else None
        top_name = next((n for n, r in best.items() if r is top), None)
        accurate = [r for r in result['at_paper_taps'].values() if r]
        goals[seed] = {
            'best_at_paper_error': top_name,
            'best_fewer_taps_than_paper': saving(top, result['paper']),
            'best_30pct_fewer_taps_met': bool(top and saving(top, result['paper']) >= 0.30),
            'best_give_up_rate': top and top['give_up_rate'],
            'best_ridges_called_flat': top and top['ridges_called_flat'],
            'best_wrong_accepted': top and top['wrong_accepted'],
            'best_rms_at_paper_taps': min(
                ((r['position_rms_mm'], r['orientation_rms_deg']) for r in accurate),
                key=lambda pair: max(pair[0] / GOALS['position'], pair[1] / GOALS['orientation']),
                default=None,
            ),
            'active_vs_fused_at_paper_error': result.get('active_vs_fused_at_paper_error'),
            'active_vs_fused_trust_at_paper_error': result.get(
                'active_vs_fused_trust_at_paper_error'
            ),
            'best_meeting_goal': result['best_meeting_goal'],
            'node_default': result['node_default'],
            'node_default_meets_goal': result['node_default_meets_goal'],
        }
    print('\n== goals')
    for seed, figures in goals.items():
        for key, value in figures.items():
            print(f'  seed {seed} {key}: {value}')
    plot(Path(args.plot), per_seed, {s: c['paper'] for s, c in comparisons.items()})
    print(f'curves: {args.plot}')
    output = {
        'episodes': args.episodes,
        'seeds': seeds,
        'paper_thresholds_nats': chosen,
        'paper_curve': {q: c.as_dict() for q, c in curves.items()},
        # Per policy, its setting with the fewest taps at the paper rule's accuracy (seed 1).
        'policies': {
            name: reported(row) for name, row in comparisons[seeds[0]]['at_paper_error'].items()
        },
        'comparisons': comparisons,
        'sweeps': {
            seed: {
                name: [reported(r) | {'decision_ms': r['decision_ms']} for r in rows]
                for name, rows in sweeps.items()
            }
            for seed, sweeps in per_seed.items()
        },
        'goals': goals,
        'plot': args.plot,
        'wall_s': round(elapsed, 1),
    }
    output['policies']['paper'] = reported(paper)
    if args.live:
        live = live_latency(models_dir, args.live)
        output['live'] = live
        print('\n== live graph latencies (episodes CLI)')
        for key, figures in live['latency'].items():
            print(f'  {key}: {figures}')
    print(json.dumps(output))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
