#!/usr/bin/env bash
# Stop the graph started by up.sh: SIGINT first (clean rclpy shutdown frees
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

wait_gone() {  # pid seconds -> 0 when the process has exited
  local pid="$1" deadline=$((SECONDS + $2))
  while kill -0 "$pid" 2>/dev/null; do
    [ $SECONDS -ge "$deadline" ] && return 1
    sleep 0.1
  done
  return 0
}

pid_files=("$CURRENT_RUN"/*.pid)
for pid_file in "${pid_files[@]}"; do
  pid_alive "$pid_file" && kill -INT "$(cat "$pid_file")" 2>/dev/null
done
status=0
for pid_file in "${pid_files[@]}"; do
  name="$(basename "$pid_file" .pid)"
  pid="$(cat "$pid_file")"
  if ! kill -0 "$pid" 2>/dev/null; then
    echo "  $name: stopped"
  elif wait_gone "$pid" "$GRACE"; then
    echo "  $name: stopped (SIGINT)"
  else
    kill -TERM "$pid" 2>/dev/null
    if wait_gone "$pid" "$GRACE"; then
      echo "  $name: stopped (SIGTERM after ${GRACE}s)"
    else
      echo "  $name: WARNING did not stop on SIGINT or SIGTERM; SIGKILL (may leak /dev/shm segments)" >&2
      kill -KILL "$pid" 2>/dev/null
      status=1
    fi
  fi
  rm -f "$pid_file"
done
echo "down.sh: graph stopped; logs kept in $(readlink -f "$CURRENT_RUN")"
exit $status
