#!/usr/bin/env bash
# The main job on a fresh clone: set up if needed, bring up the simulated
# graph (sim controller, sim camera, tracker, bridge), show its topics and
# live rates, command one tap through the bridge and print the observation the
# tracker made of it, then stop the graph (or keep it with --keep).
#
# usage: tactile_ws/demo.sh [--keep] [--params FILE]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
KEEP=0
UP_ARGS=(--sim)
while [ $# -gt 0 ]; do
  case "$1" in
    --keep) KEEP=1 ;;
    --params) UP_ARGS+=(--params "$2"); shift ;;
    -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
  shift
done

"$ROOT/tactile_ws/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/tactile_ws/env.sh"
[ $KEEP -eq 1 ] || trap '"$ROOT/tactile_ws/down.sh"' EXIT

"$ROOT/tactile_ws/up.sh" "${UP_ARGS[@]}"
echo; echo "== topics (ros2 topic list -t)"
ros2 topic list -t
echo; echo "== status (tactile_ws/status.sh)"
"$ROOT/tactile_ws/status.sh"
echo; echo "== one tap on stimulus 5 at +2 mm, 30 deg (ros2 run abb_rapid_bridge tap)"
ros2 topic echo /tactip/tap --once --truncate-length 16 --timeout 30 > "$(readlink -f "$ROOT/runs/current")/tap.yaml" &
ECHO_PID=$!
sleep 1.5
ros2 run abb_rapid_bridge tap --stimulus 5 --position-mm 2 --orientation-deg 30
if wait "$ECHO_PID"; then
  echo "the tracker's observation of that tap (/tactip/tap, first 16 of 254 values):"
  cat "$(readlink -f "$ROOT/runs/current")/tap.yaml"
fi
if [ $KEEP -eq 1 ]; then
  echo; echo "graph left running: watch it with 'ros2 topic echo /tactip/tap', stop it with tactile_ws/down.sh"
fi
