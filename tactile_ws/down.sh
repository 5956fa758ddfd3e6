#!/usr/bin/env bash
# Stop the graph started by up.sh: its supervisors first (so that nothing
# restarts), then every node by its pid: SIGINT first (clean rclpy shutdown frees
# Fast DDS shared memory), SIGTERM after a grace period, SIGKILL only as a
# last resort, with a warning.
#
# usage: tactile_ws/down.sh [--grace SECONDS]
set -uo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
GRACE=8
[ "${1:-}" = --grace ] && GRACE="$2"

if [ ! -L "$CURRENT_RUN" ] || ! compgen -G "$CURRENT_RUN/*.pid" >/dev/null; then
  echo "down.sh: nothing to stop (no run under $RUNS_DIR)"
  exit 0
fi

stop_supervisors "$CURRENT_RUN"
stop_pid_files "$GRACE" "$CURRENT_RUN"/*.pid
status=$?
echo "down.sh: graph stopped; logs kept in $(readlink -f "$CURRENT_RUN")"
exit $status
