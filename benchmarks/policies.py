"""The three decision policies on the same seeded episodes, against the issue's goals.

    .venv/bin/python benchmarks/policies.py [--episodes 300] [--models models] [--live 10]

Runs the ROS-free loop (``decision_core.EpisodeRunner`` with the simulated
TacTip's fast path and the trained models, no ROS) for the paper, fused and
active policies on the same episodes: a random stimulus, a random start
offset (+/-15 mm across the ridge, +/-90 deg). First it draws the paper's
curve (single-tap RMS error and rejection rate against the entropy
threshold, on a fresh simulated test set) and takes the threshold it
recommends: the loosest whose accepted-tap RMS error meets the goal (0.7 mm,
3 deg), or failing that the most accurate one rejecting at most half. The
fused and active policies are run at that threshold plus offsets from 0 to
1.5 nat (their entropy is the exact one of the grid posterior; Huber's
estimate is 0.5 nat lower for a Gaussian); each is reported at the loosest
offset whose errors are no worse than the paper policy's, and at the loosest
within the goal (0.7 mm, 3 deg). Taps are counted per accepted decision,
per episode (every episode ends in one Decision, a give-up after max_taps
included, so the robot's cost is the taps per episode) and on the episodes
both compared policies accept (a policy that rescues hard episodes the other
gives up on pays for them per accepted decision).

``--live N`` also brings up the simulated graph (tactile_ws/up.sh --sim with
the models) and runs N episodes through it with the ``episodes`` CLI for the
latency figures (TapObservation -> TactilePrediction, prediction -> next Tap
goal or Decision, AT_DEPTH -> prediction).

Needs trained models (``tactile_ws/demo.sh`` trains them into models/).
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
from mdn_perception.evaluation import rejection_curve, rejection_for_target  # noqa: E402
from mdn_perception.mixture import difference  # noqa: E402
from sequential_decision.ambiguity import AmbiguityMap, AmbiguityMapError  # noqa: E402
from sequential_decision.ambiguity_cli import load_models  # noqa: E402
from sequential_decision.decision_core import (  # noqa: E402
    EpisodeRunner,
    Pose2D,
    SendTap,
    TargetLimits,
    Timeouts,
)
from sequential_decision.episode_metrics import (  # noqa: E402
    EpisodeResult,
    label_truth,
    summarise,
    summary_lines,
)
from sequential_decision.fusion import on_episode_circle  # noqa: E402
from sequential_decision.policies import HUBER_GAP, PolicySettings  # noqa: E402
from sim_tactip.sim import MAX_POSITION_MM, TacTipSim  # noqa: E402
from tactile_common.plate import N_STIMULI, Plate  # noqa: E402
from tqdm import tqdm  # noqa: E402

torch.set_num_threads(1)

GOALS = {'position': 0.7, 'orientation': 3.0}  # RMS, mm and deg
QUANTITIES = ('position', 'orientation')
THRESHOLDS = np.round(np.arange(-3.0, 5.01, 0.25), 2)
FUSED_OFFSETS = tuple(HUBER_GAP + d for d in (-0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0))
WORKSPACE = (-0.33, 0.33, -0.10, 0.10)
YAW = (-np.pi / 2, np.pi / 2)


class SimulatedRig:
    """Taps on the simulated plate, predicted by the trained models: the loop without ROS."""

    def __init__(self, models: dict, plate: Plate, seed: int):
        self.models = models
        self.plate = plate
        self.sim = TacTipSim(seed=seed)
        self.tap_id = 0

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
        return {q: on_episode_circle(q, m.predict(x)) for q, m in self.models.items()}

    def close(self):
        self.sim.close()


def run_episode(rig: SimulatedRig, runner: EpisodeRunner) -> EpisodeRunner:
    """Drive one runner to its end: each SendTap becomes a tap, an id and a prediction."""
    actions = runner.begin()
    while not runner.done:
        (send,) = [a for a in actions if isinstance(a, SendTap)]
        rig.tap_id += 1
        mixtures = rig.predict(rig.observe(send.pose))
        runner.on_tap_id(rig.tap_id)
        runner.on_prediction(rig.tap_id, mixtures)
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
    results = []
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
        run_episode(rig, runner)
        truth = rig.plate.label(start.x, start.theta)
        outcome = runner.outcome
        results.append(
            EpisodeResult(
                accepted=outcome.accepted,
                n_taps=len(outcome.tap_ids),
                truth=label_truth(truth),
                estimate={q: e.mode for q, e in outcome.estimates.items()},
                reason=outcome.reason,
            )
        )
    # Per episode: its taps if accepted, else None (for comparisons on shared episodes).
    return {
        **summarise(results),
        'accepted_taps': [r.n_taps if r.accepted else None for r in results],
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
            mixture = on_episode_circle(q, rig.models[q].predict(x))
            errors[q].append(difference(mixture.mode(), truth, mixture.period))
            entropies[q].append(mixture.entropy())
    return {q: (np.concatenate(errors[q]), np.concatenate(entropies[q])) for q in QUANTITIES}


def recommended(error, entropy, goal) -> float:
    """The loosest threshold meeting the goal; else the most accurate rejecting <= 50 %."""
    target = rejection_for_target(error, entropy, goal)
    if target.reached:
        return float(target.threshold)
    curve = rejection_curve(error, entropy, THRESHOLDS)
    usable = [(r, t) for t, r, x in zip(*curve.as_dict().values(), strict=True) if x <= 0.5]
    return float(min(usable)[1]) if usable else float(THRESHOLDS[-1])


def no_worse(candidate: dict, reference: dict) -> bool:
    for q, unit in (('position', 'mm'), ('orientation', 'deg')):
        a, b = candidate[f'{q}_rms_{unit}'], reference[f'{q}_rms_{unit}']
        if a is None or (b is not None and a > b):
            return False
    return True


WITHIN_GOALS = {'position_rms_mm': GOALS['position'], 'orientation_rms_deg': GOALS['orientation']}


def saving(candidate: dict | None, reference: dict | None, key: str) -> float | None:
    """The fraction of ``key`` (taps per accepted decision or per episode) saved; for
    'shared', of the taps on the episodes both policies accepted."""
    if not candidate or not reference:
        return None
    if key == 'shared':
        pairs = [
            (a, b)
            for a, b in zip(candidate['accepted_taps'], reference['accepted_taps'], strict=True)
            if a is not None and b is not None
        ]
        return (
            round(1.0 - sum(a for a, _ in pairs) / sum(b for _, b in pairs), 3) if pairs else None
        )
    if not reference.get(key) or candidate.get(key) is None:
        return None
    return round(1.0 - candidate[key] / reference[key], 3)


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
    parser.add_argument('--episodes', type=int, default=300)
    parser.add_argument('--models', default=str(ROOT / 'models'))
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--curve-taps', type=int, default=300, help='test taps per stimulus')
    parser.add_argument('--live', type=int, default=0, help='episodes through the live graph')
    args = parser.parse_args(argv)
    models_dir = Path(args.models).resolve()
    models = load_models(models_dir)
    missing = [q for q in QUANTITIES if q not in models]
    if missing:
        print(f'policies: no {", ".join(missing)} model in {models_dir}', file=sys.stderr)
        return 1
    plate = Plate.load()
    rig = SimulatedRig(models, plate, seed=args.seed + 100)
    started = time.monotonic()
    single = paper_curve(rig, args.curve_taps, seed=args.seed + 200)
    chosen = {q: recommended(*single[q], GOALS[q]) for q in QUANTITIES}
    curves = {q: rejection_curve(*single[q], THRESHOLDS) for q in QUANTITIES}
    print('== the paper policy curve (single taps, simulated test set):')
    for q, unit in (('position', 'mm'), ('orientation', 'deg')):
        print(f'  {q}: threshold (nats) -> RMS ({unit}), rejected; recommended {chosen[q]:+.2f}')
        curve = curves[q]
        for threshold, rms, rejected in list(zip(*curve.as_dict().values(), strict=True))[::2]:
            print(f'    {threshold:+5.2f} -> {rms:6.2f}  {rejected:6.1%}')
    try:
        ambiguity = AmbiguityMap.load(models_dir / 'ambiguity.json')
    except AmbiguityMapError as error:
        print(f'  ({error}; the active policy is not run)')
        ambiguity = None

    starts = episode_starts(plate, args.episodes, args.seed)
    thresholds = {**chosen, 'curvature': 0.0}
    paper = run_policy(
        rig, starts, PolicySettings('paper', thresholds=thresholds), None, args.seed, 'paper'
    )
    rows = {'paper': {'threshold_offset': 0.0, **paper}}
    sweeps = {}
    for policy in ('fused', 'active') if ambiguity else ('fused',):
        sweeps[policy] = []
        for offset in FUSED_OFFSETS:
            settings = PolicySettings(
                policy,
                thresholds=thresholds,
                fused_thresholds={q: v + offset for q, v in thresholds.items()},
            )
            figures = run_policy(
                rig, starts, settings, ambiguity, args.seed, f'{policy} {offset:+.1f}'
            )
            sweeps[policy].append({'threshold_offset': offset, **figures})
        for name, reference in ((policy, paper), (f'{policy}_within_goal', WITHIN_GOALS)):
            matching = [row for row in sweeps[policy] if no_worse(row, reference)]
            rows[name] = max(matching, key=lambda r: r['threshold_offset']) if matching else None
    wide = None
    if rows.get('active'):
        # The same active policy with the re-tap region widened to the whole training range:
        # does the choice of location gain more when it may move further?
        offset = rows['active']['threshold_offset']
        settings = PolicySettings(
            'active',
            thresholds=thresholds,
            fused_thresholds={q: v + offset for q, v in thresholds.items()},
            region_mm=15.0,
        )
        wide = {
            'threshold_offset': offset,
            'region_mm': 15.0,
            **run_policy(rig, starts, settings, ambiguity, args.seed, 'active +-15 mm'),
        }
    rig.close()
    elapsed = time.monotonic() - started

    print(f'\n== {args.episodes} seeded episodes per policy (ROS-free loop, {elapsed:.0f} s)')
    for policy in ('paper', 'fused', 'active'):
        for row in sweeps.get(policy, [rows['paper']] if policy == 'paper' else []):
            tags = []
            if row is rows.get(policy) and policy != 'paper':
                tags.append("loosest no worse than the paper policy")
            if row is rows.get(f'{policy}_within_goal'):
                tags.append('loosest within 0.7 mm and 3 deg')
            tag = f" <= {'; '.join(tags)}" if tags else ''
            print(f"  {policy} (threshold +{row['threshold_offset']:.2f} nat){tag}:")
            for line in summary_lines(row):
                print(f'      {line}')
    if wide:
        print(f"  active, re-tap region +/-15 mm (threshold +{wide['threshold_offset']:.1f} nat):")
        for line in summary_lines(wide):
            print(f'      {line}')
    goals = {'paper_within_0.7mm_3deg': no_worse(paper, WITHIN_GOALS)}
    # Fused against the paper policy, active against fused: at the paper policy's errors and
    # within the goal's; taps per accepted decision (the figure) and per episode.
    comparisons = (('fused', 'paper', 0.30), ('active', 'fused', 0.15))
    for policy, baseline, wanted in comparisons:
        for variant, label in (('', 'at_paper_error'), ('_within_goal', 'within_goal')):
            row = rows.get(policy + variant)
            reference = paper if baseline == 'paper' else rows.get(baseline + variant)
            for per in ('decision', 'episode'):
                saved = saving(row, reference, f'taps_per_{per}')
                goals[f'{policy}_vs_{baseline}_{label}_fewer_taps_per_{per}'] = saved
            saved = saving(row, reference, 'shared')
            goals[f'{policy}_vs_{baseline}_{label}_fewer_taps_on_episodes_both_accept'] = saved
            saved = goals[f'{policy}_vs_{baseline}_{label}_fewer_taps_per_decision']
            goals[f'{policy}_{label}_goal_{wanted:.0%}_met'] = bool(saved and saved >= wanted)
    print('\n== goals')
    for key, value in goals.items():
        print(f'  {key}: {value}')
    output = {
        'episodes': args.episodes,
        'seed': args.seed,
        'paper_thresholds_nats': chosen,
        'paper_curve': {q: c.as_dict() for q, c in curves.items()},
        'policies': rows,
        'sweeps': sweeps,
        'active_wide_region': wide,
        'goals': goals,
        'wall_s': round(elapsed, 1),
    }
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
