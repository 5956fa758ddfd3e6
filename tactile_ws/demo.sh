#!/usr/bin/env bash
# The main job on a fresh clone: set up if needed; if no trained models are
# present, generate a simulated data set and train the models (position,
# orientation, curvature MDNs) and the active policy's ambiguity map; bring up
# the simulated graph (sim controller, sim camera, tracker, bridge, predictor,
# decision node); run episodes on random stimuli and poses, printing each
# tap's prediction with its uncertainty and each decision as it happens, then
# a summary (errors against the ground truth, taps per decision, rejection
# and give-up rates, latencies); stop the graph (or keep it with --keep).
#
# usage: tactile_ws/demo.sh [--policy fused|paper|active] [--episodes N] [--retrain]
#                           [--keep] [--params FILE]
#   models: $TACTILE_MODELS_DIR (default models/), data set: $TACTILE_DATA_DIR (default data/)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
KEEP=0
RETRAIN=0
POLICY=fused  # the node's default: benchmarks/policies.py's best setting (docs/benchmarks.md)
EPISODES=3
PARAMS="$ROOT/tactile_ws/params/graph.yaml"
MODELS="${TACTILE_MODELS_DIR:-$ROOT/models}"
DATA="${TACTILE_DATA_DIR:-$ROOT/data}"
# Training within the demo's time budget (about 1 min for the three models on a quiet 2-core
# machine): the optimisation results' hyperparameters when committed under results/, at most
# this many epochs (the committed configurations' early stopping ends at 50-150).
DEMO_EPOCHS=100
DEMO_PATIENCE=15
while [ $# -gt 0 ]; do
  case "$1" in
    --keep) KEEP=1 ;;
    --retrain) RETRAIN=1 ;;
    --policy) POLICY="$2"; shift ;;
    --episodes) EPISODES="$2"; shift ;;
    --params) PARAMS="$(cd "$(dirname "$2")" && pwd)/$(basename "$2")"; shift ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done
case "$POLICY" in paper|fused|active) ;; *) echo "demo.sh: --policy must be paper, fused or active" >&2; exit 2 ;; esac
[[ "$EPISODES" =~ ^[1-9][0-9]*$ ]] || { echo "demo.sh: --episodes must be a positive integer" >&2; exit 2; }
[ -f "$PARAMS" ] || { echo "demo.sh: parameter file $PARAMS does not exist" >&2; exit 2; }
STARTED=$(date +%s)

"$ROOT/tactile_ws/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/tactile_ws/env.sh"
export OMP_NUM_THREADS=1

# The optimisation results' configuration of a quantity's MDN, if any is committed.
optimised_config() {
  [ -d "$ROOT/results" ] || return 0
  # The experiment's aliasing-trained MDN (the demo trains on every tap), else an optimise run's.
  find "$ROOT/results" \( -name "$1-mdn-aliasing.json" -o -name "*mdn*$1*.json" \) 2>/dev/null \
    | sort | head -n 1
}

# The loop's training taps span +/-20 mm across the crest, not the experiment's +/-15 mm:
# episodes start up to 15 mm off and re-tap up to region_mm (5) further, and models that never
# felt those taps are confidently wrong there (docs/benchmarks.md, closed loop).
LOOP_DATA="$DATA/loop_train.h5"
train_models() {
  mkdir -p "$MODELS" "$DATA"
  if [ ! -f "$LOOP_DATA" ]; then
    echo "== no data set: simulating 9000 taps (9 stimuli x 1000, +/-20 mm, +/-90 deg)"
    ros2 run sim_tactip generate_dataset --stimuli 1-9 --taps-per-stimulus 1000 --seed 1 \
      --position-range-mm 20 --out "$LOOP_DATA"
  fi
  for quantity in position orientation curvature; do
    config="$(optimised_config "$quantity")"
    limits=(--epochs "$DEMO_EPOCHS" --patience "$DEMO_PATIENCE")
    if [ -n "$config" ]; then
      echo "== training the $quantity MDN (hyperparameters from ${config#"$ROOT"/}, <= $DEMO_EPOCHS epochs)"
      if ros2 run mdn_perception train --data "$LOOP_DATA" --quantity "$quantity" \
          --out "$MODELS/$quantity.pt" --config "$config" "${limits[@]}"; then
        continue
      fi
      echo "   that configuration did not train; falling back to the documented defaults"
    fi
    echo "== training the $quantity MDN (defaults: 2 x 256, MDN5, <= $DEMO_EPOCHS epochs)"
    ros2 run mdn_perception train --data "$LOOP_DATA" --quantity "$quantity" \
      --out "$MODELS/$quantity.pt" "${limits[@]}"
  done
  make_map
}
# The map of where the models find taps ambiguous (the active policy's), with the trust in
# their entropy calibrated on taps they have not seen (a fresh simulated set, seed 2).
HELD_OUT="$DATA/loop_held_out.h5"
make_map() {
  if [ ! -f "$HELD_OUT" ]; then
    echo "== simulating 9000 held-out taps (seed 2) to calibrate the trust in the models"
    ros2 run sim_tactip generate_dataset --stimuli 1-9 --taps-per-stimulus 1000 --seed 2 \
      --position-range-mm 20 --out "$HELD_OUT" --quiet
  fi
  echo "== where the models find taps ambiguous, and how far their entropy can be trusted"
  ros2 run sequential_decision ambiguity_map --models "$MODELS" --data "$LOOP_DATA" \
    --held-out "$HELD_OUT" --out "$MODELS/ambiguity.json"
}

if [ $RETRAIN -eq 1 ] || [ ! -f "$MODELS/position.pt" ] || [ ! -f "$MODELS/orientation.pt" ] \
    || [ ! -f "$MODELS/curvature.pt" ] || [ ! -f "$MODELS/ambiguity.json" ]; then
  train_models
else
  echo "== trained models found in $MODELS (tactile_ws/demo.sh --retrain trains them again)"
  grep -q '"trust"' "$MODELS/ambiguity.json" || make_map  # a map from before the calibration
fi

RUN_PARAMS="$(mktemp "${TMPDIR:-/tmp}/demo-params.XXXXXX.yaml")"
cleanup() {
  rm -f "$RUN_PARAMS"
  [ $KEEP -eq 1 ] || "$ROOT/tactile_ws/down.sh"
}
trap cleanup EXIT
{
  cat "$PARAMS"
  printf '\npredictor:\n  ros__parameters:\n    models: %s\n' "$MODELS"
  printf 'decision:\n  ros__parameters:\n    policy: %s\n    ambiguity_map: %s\n' \
    "$POLICY" "$MODELS/ambiguity.json"
  # The bridge's fastest allowed moves (the demo is about the decisions, not the travel), and
  # 0.5 s at depth for the tracker's 5 frames, so a loaded machine's slower camera still makes it.
  printf 'bridge:\n  ros__parameters:\n    travel_speed: 0.05\n    tap_speed: 0.02\n    dwell: 0.5\n'
  printf 'tracker:\n  ros__parameters:\n    tap_window_s: 0.5\n'
} >"$RUN_PARAMS"

"$ROOT/tactile_ws/up.sh" --sim --params "$RUN_PARAMS"
echo
echo "== $EPISODES episode(s), $POLICY policy (ros2 run sequential_decision episodes; change the policy"
echo "   live with: ros2 param set /decision policy fused)"
status=0
ros2 run sequential_decision episodes --count "$EPISODES" || status=$?
echo "demo: $(( $(date +%s) - STARTED )) s in all"
if [ $KEEP -eq 1 ]; then
  echo "graph left running: more episodes with 'ros2 run sequential_decision episodes --count 5',"
  echo "watch with 'ros2 topic echo /tactip/decision', stop with tactile_ws/down.sh"
fi
exit $status
