# Shared by up.sh, down.sh and status.sh: paths and the node registry.
TACTILE_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
RUNS_DIR="${TACTILE_RUNS_DIR:-$TACTILE_ROOT/runs}"
CURRENT_RUN="$RUNS_DIR/current"
GRAPH_CONF="$TACTILE_ROOT/tactile_ws/graph.conf"

# Print "name mode package executable wait_topics params" for each registered node.
graph_nodes() {
  grep -v '^\s*#' "$GRAPH_CONF" | grep -v '^\s*$'
}

# Is the pid in this pid file alive?
pid_alive() {
  local pid_file="$1"
  [ -f "$pid_file" ] && kill -0 "$(cat "$pid_file")" 2>/dev/null
}
