#!/usr/bin/env bash
# Which nodes of the current run are alive, their restarts and last exit (code,
# reason, the log's last line), what each last said on its ~/status (the
# predictor without a model says so, and how to make one), and the rate of the
# main topics. Exits 1 while a node of the run is down (restarting or left down)
# or none is alive.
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
# shellcheck disable=SC1091
source "$TACTILE_ROOT/tactile_ws/env.sh"
echo "nodes:"
python3 -m tactile_common.supervisor show --run-dir "$CURRENT_RUN"
down=$?
alive=()
for pid_file in "$CURRENT_RUN"/*.pid; do
  [ -e "$pid_file" ] && pid_alive "$pid_file" && alive+=("$(basename "$pid_file" .pid)")
done
[ ${#alive[@]} -gt 0 ] || { echo "  (none alive)"; exit 1; }
echo "status messages (~/status):"
ros2 run tactile_common graph_probe statuses --nodes "$(IFS=,; echo "${alive[*]}")" --timeout 5
echo "topic rates over ${SECONDS_TO_MEASURE}s:"
ros2 run tactile_common graph_probe rates --topics "$MAIN_TOPICS" --seconds "$SECONDS_TO_MEASURE"
[ $down -eq 0 ]
