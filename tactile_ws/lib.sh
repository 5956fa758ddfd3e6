# Shared by up.sh, down.sh and status.sh: paths, the node registry, supervisors.
TACTILE_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS_DIR="${TACTILE_RUNS_DIR:-$TACTILE_ROOT/runs}"
CURRENT_RUN="$RUNS_DIR/current"
GRAPH_CONF="$TACTILE_ROOT/tactile_ws/graph.conf"

# Print "name mode package executable wait_topics params" for each registered node.
graph_nodes() {
  grep -v '^\s*#' "$GRAPH_CONF" | grep -v '^\s*$'
}

# Is process $1 running? A zombie (exited, its parent has not collected it yet, as
# up.sh's nodes while up.sh runs) is not.
proc_running() {
  kill -0 "$1" 2>/dev/null && [ "$(sed 's/.*) //' "/proc/$1/stat" 2>/dev/null | cut -d' ' -f1)" != Z ]
}

# Is the pid in this pid file alive?
pid_alive() {
  local pid_file="$1"
  [ -f "$pid_file" ] && proc_running "$(cat "$pid_file")"
}

# Wait up to $2 seconds for process $1 to exit; 0 once it has.
wait_gone() {
  local pid="$1" deadline=$((SECONDS + $2))
  while proc_running "$pid"; do
    [ $SECONDS -ge "$deadline" ] && return 1
    sleep 0.1
  done
  return 0
}

# Stop the processes of these pid files (NAME.pid) and remove the files: SIGINT to all
# first (a clean rclpy shutdown frees Fast DDS shared memory), SIGTERM to those still
# running after GRACE seconds, SIGKILL only as a last resort, with a warning.
# usage: stop_pid_files GRACE PID_FILE...; returns 1 if any needed SIGKILL.
stop_pid_files() {
  local grace="$1" status=0 pid_file name pid
  shift
  for pid_file in "$@"; do
    pid_alive "$pid_file" && kill -INT "$(cat "$pid_file")" 2>/dev/null
  done
  for pid_file in "$@"; do
    name="$(basename "$pid_file" .pid)"
    pid="$(cat "$pid_file")"
    if ! proc_running "$pid"; then
      echo "  $name: stopped"
    elif wait_gone "$pid" "$grace"; then
      echo "  $name: stopped (SIGINT)"
    else
      kill -TERM "$pid" 2>/dev/null
      if wait_gone "$pid" "$grace"; then
        echo "  $name: stopped (SIGTERM after ${grace}s)"
      else
        echo "  $name: WARNING did not stop on SIGINT or SIGTERM; SIGKILL (may leak /dev/shm segments)" >&2
        kill -KILL "$pid" 2>/dev/null
        status=1
      fi
    fi
    rm -f "$pid_file"
  done
  return $status
}

# Start a node under its supervisor (tactile_common.supervisor: restarts it when it exits,
# records its state in $RUN/supervisors/NAME.json); the supervisor's pid goes to
# $RUN/supervisors/NAME.pid, the node's to $RUN/NAME.pid and to STARTED_PID once known (not
# printed: in a $(...) subshell the supervisor would lose up.sh's job control). Restarts
# begin once up.sh has created $RUN/supervisors/up (the graph is up): a node that exits
# during the bring-up is a failed bring-up, not restarted.
# usage: start_supervised RUN NAME [SUPERVISOR_OPTION...] -- COMMAND...
start_supervised() {
  local run="$1" name="$2" deadline
  shift 2
  mkdir -p "$run/supervisors"
  python3 -m tactile_common.supervisor run --name "$name" --run-dir "$run" \
    --armed-by "$run/supervisors/up" "$@" \
    >>"$run/supervisors/$name.log" 2>&1 </dev/null &
  echo $! >"$run/supervisors/$name.pid"
  deadline=$((SECONDS + 30))
  until [ -s "$run/$name.pid" ]; do
    if ! proc_running "$(cat "$run/supervisors/$name.pid")" || [ $SECONDS -ge "$deadline" ]; then
      echo "supervisor of $name did not start it; see $run/supervisors/$name.log" >&2
      return 1
    fi
    sleep 0.05
  done
  STARTED_PID="$(cat "$run/$name.pid")"
}

# Stop the supervisors of run $1 (SIGTERM; each exits at once, leaving its node running), so
# that nothing restarts a node stopped next; waits until they are gone.
stop_supervisors() {
  local pid_file pid
  for pid_file in "$1"/supervisors/*.pid; do
    [ -e "$pid_file" ] || continue
    pid_alive "$pid_file" && kill -TERM "$(cat "$pid_file")" 2>/dev/null
  done
  for pid_file in "$1"/supervisors/*.pid; do
    [ -e "$pid_file" ] || continue
    pid="$(cat "$pid_file")"
    wait_gone "$pid" 5 || { echo "  supervisor of $(basename "$pid_file" .pid) did not stop; SIGKILL" >&2; kill -KILL "$pid" 2>/dev/null; }
    rm -f "$pid_file"
  done
}
