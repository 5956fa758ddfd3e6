#!/usr/bin/env bash
# Which nodes of the current run are alive, what each last said on its ~/status
# (the predictor without a model says so, and how to make one), and the rate of
# the main topics. Exits 1 when a node of the run is dead or none is alive.
#
# usage: tactile_ws/status.sh [--seconds N]
set -uo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
SECONDS_TO_MEASURE=2
[ "${1:-}" = --seconds ] && SECONDS_TO_MEASURE="$2"
MAIN_TOPICS=/tactip/image_raw,/tactip/displacement,/tactip/tap,/tactip/prediction,/tactip/decision,/robot/pose,/robot/tap_event

if [ ! -L "$CURRENT_RUN" ]; then
  echo "status.sh: no run under $RUNS_DIR (start one with tactile_ws/up.sh)"
  exit 1
fi
echo "run: $(readlink -f "$CURRENT_RUN")"
echo "nodes:"
alive=()
dead=0
for pid_file in "$CURRENT_RUN"/*.pid; do
  [ -e "$pid_file" ] || continue
  name="$(basename "$pid_file" .pid)"
  if pid_alive "$pid_file"; then
    echo "  $name: alive (pid $(cat "$pid_file"))"; alive+=("$name")
  else
    echo "  $name: DEAD (see $(readlink -f "$CURRENT_RUN")/$name.log)"; dead=$((dead + 1))
  fi
done
[ ${#alive[@]} -gt 0 ] || { echo "  (none alive)"; exit 1; }
# shellcheck disable=SC1091
source "$TACTILE_ROOT/tactile_ws/env.sh"
echo "status messages (~/status):"
ros2 run tactile_common graph_probe statuses --nodes "$(IFS=,; echo "${alive[*]}")" --timeout 5
echo "topic rates over ${SECONDS_TO_MEASURE}s:"
ros2 run tactile_common graph_probe rates --topics "$MAIN_TOPICS" --seconds "$SECONDS_TO_MEASURE"
[ $dead -eq 0 ]
