#!/usr/bin/env bash
# Bring up the graph without launch files: each node of tactile_ws/graph.conf
# through `ros2 run`, in the background, with its log and pid file under
# runs/<time>/ (runs/current points at the latest). Waits until each node and
# its topics exist, then reports. A bring-up that fails (a node exits, or is not
# up within --timeout) names the node, its exit code and the end of its log, and
# stops every node it started (SIGINT, then SIGTERM), unless --keep-partial.
# Each node runs under a supervisor (tactile_common.supervisor) that restarts it when
# it exits (backoff 1, 2, 4 ... s, at most 30 s; left down after 5 restarts within
# 60 s), logging each restart to runs/<time>/restarts.log; status.sh shows them.
#
# usage: tactile_ws/up.sh [--sim|--real] [--params FILE] [--record] [--view] [--timeout SECONDS]
#                         [--keep-partial] [--no-respawn]
#   --record        also record the graph's main topics to runs/<time>/graph.mcap
#                   (tactip_driver record; down.sh closes the file cleanly)
#   --view          also serve the Foxglove live view on ws://127.0.0.1:8765 (tactile_tools
#                   live_view, node name live_view; its parameters from the --params file)
#   --keep-partial  after a failed bring-up, leave the nodes that did start running (to
#                   look at them; tactile_ws/down.sh stops them)
#   --speed N|max   (--sim only) simulated time: sim_controller publishes /clock at N x the
#                   wall clock, or as fast as the graph keeps up with 'max'; every node runs
#                   with use_sim_time (docs/sim_tactip.md "Simulated time"). Default: real time
#   --no-respawn    do not restart a node that exits (its exit is still recorded)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"

MODE=sim
PARAMS="$TACTILE_ROOT/tactile_ws/params/graph.yaml"
TIMEOUT=60
RECORD=0
VIEW=0
KEEP_PARTIAL=0
SPEED=''
RESPAWN_ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --sim) MODE=sim ;;
    --real) MODE=real ;;
    --params) PARAMS="$(cd "$(dirname "$2")" && pwd)/$(basename "$2")"; shift ;;
    --timeout) TIMEOUT="$2"; shift ;;
    --record) RECORD=1 ;;
    --view) VIEW=1 ;;
    --keep-partial) KEEP_PARTIAL=1 ;;
    --speed) [ $# -ge 2 ] || { echo "up.sh: --speed needs N or max" >&2; exit 2; }; SPEED="$2"; shift ;;
    --no-respawn) RESPAWN_ARGS=(--no-respawn) ;;
    -h|--help) sed -n '2,23p' "$0"; exit 0 ;;
    *) echo "up.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
  shift
done
[ -f "$PARAMS" ] || { echo "up.sh: parameter file $PARAMS does not exist" >&2; exit 2; }
SIM_ARGS=()
if [ -n "$SPEED" ]; then
  [ "$MODE" = sim ] || { echo "up.sh: --speed is for --sim only: --real never uses simulated time" >&2; exit 2; }
  [ "$SPEED" = max ] || [[ "$SPEED" =~ ^[0-9]*\.?[0-9]+$ && ! "$SPEED" =~ ^0*\.?0*$ ]] \
    || { echo "up.sh: --speed needs a number > 0 or 'max', got '$SPEED'" >&2; exit 2; }
  # every node follows /clock; only sim_controller declares sim_speed: it owns the time
  # (quoted: a string parameter, so that 3 is not taken for an integer)
  SIM_ARGS=(-p use_sim_time:=true -p "sim_speed:='$SPEED'")
fi

if [ -L "$CURRENT_RUN" ] && compgen -G "$CURRENT_RUN/*.pid" >/dev/null; then
  for pid_file in "$CURRENT_RUN"/*.pid "$CURRENT_RUN"/supervisors/*.pid; do
    if pid_alive "$pid_file"; then
      echo "up.sh: a graph is already running ($(readlink -f "$CURRENT_RUN")); stop it with tactile_ws/down.sh" >&2
      exit 1
    fi
  done
fi

"$TACTILE_ROOT/tactile_ws/setup.sh" >/dev/null
# shellcheck disable=SC1091
source "$TACTILE_ROOT/tactile_ws/env.sh"

RUN="$RUNS_DIR/$(date +%Y%m%d-%H%M%S)-$MODE"
mkdir -p "$RUN"
ln -sfn "$RUN" "$CURRENT_RUN"
echo "up.sh: mode $MODE, parameters $PARAMS, run directory $RUN"

started_names=()
wait_topics=()
watch=()

# A failed or interrupted bring-up stops what it started (unless --keep-partial).
give_up() {
  local why="$1" pid_files=()
  echo "up.sh: bring-up FAILED: $why" >&2
  if [ $KEEP_PARTIAL -eq 1 ]; then
    echo "up.sh: --keep-partial: the nodes still alive keep running; tactile_ws/down.sh stops them" >&2
    exit 1
  fi
  stop_supervisors "$RUN"  # first, so that nothing restarts what is stopped next
  for name in "${started_names[@]}"; do pid_files+=("$RUN/$name.pid"); done
  if [ ${#pid_files[@]} -gt 0 ]; then
    echo "up.sh: stopping the ${#pid_files[@]} processes it started (--keep-partial keeps them):" >&2
    stop_pid_files 8 "${pid_files[@]}" >&2 || true
  fi
  echo "up.sh: logs kept in $RUN" >&2
  exit 1
}
trap 'give_up "interrupted"' INT TERM

# Job control gives each background node its own process group, so SIGINT
# from down.sh reaches it instead of being ignored as in a plain script (and a
# Ctrl-C at this terminal reaches only up.sh, which then stops them itself).
set -m
while read -r name mode package executable topics node_params; do
  [ "$mode" = both ] || [ "$mode" = "$MODE" ] || continue
  if ! prefix="$(python3 -c "from ament_index_python.packages import get_package_prefix as p; print(p('$package'))" 2>/dev/null)" \
      || [ ! -x "$prefix/lib/$package/$executable" ]; then
    echo "  $name: SKIPPED ($package $executable is not built in this workspace)"
    continue
  fi
  param_args=()
  [ "$node_params" = - ] || param_args+=(--params-file "$TACTILE_ROOT/tactile_ws/params/$node_params")
  param_args+=(--params-file "$PARAMS" "${SIM_ARGS[@]}")
  start_supervised "$RUN" "$name" "${RESPAWN_ARGS[@]}" -- \
    ros2 run "$package" "$executable" --ros-args -r "__node:=$name" "${param_args[@]}" \
    || give_up "$name did not start"
  pid=$STARTED_PID
  echo "  $name: started ($package $executable, pid $pid, log $RUN/$name.log)"
  started_names+=("$name")
  watch+=("$name=$pid")
  wait_topics+=("$topics")
done < <(graph_nodes)
if [ $RECORD -eq 1 ]; then
  # Not restarted: a new recorder would need a new file (this one stays readable to its
  # last flush); its exit is recorded and shown like a node's.
  start_supervised "$RUN" recorder --no-respawn -- \
    ros2 run tactip_driver record -o "$RUN/graph.mcap" || give_up "recorder did not start"
  pid=$STARTED_PID
  echo "  recorder: started (tactip_driver record -o $RUN/graph.mcap, pid $pid)"
  started_names+=(recorder)
  watch+=("recorder=$pid")
fi
if [ $VIEW -eq 1 ]; then
  start_supervised "$RUN" live_view "${RESPAWN_ARGS[@]}" -- \
    ros2 run tactile_tools live_view --ros-args -r __node:=live_view --params-file "$PARAMS" "${SIM_ARGS[@]}" \
    || give_up "live_view did not start"
  pid=$STARTED_PID
  echo "  live_view: started (tactile_tools live_view, pid $pid, log $RUN/live_view.log)"
  started_names+=(live_view)
  watch+=("live_view=$pid")
fi
set +m

if [ ${#started_names[@]} -eq 0 ]; then
  echo "up.sh: no node of mode $MODE is built; nothing runs" >&2
  exit 1
fi

nodes_csv="$(IFS=,; echo "${started_names[*]}")"
topics_csv="$(IFS=,; echo "${wait_topics[*]}")"
watch_csv="$(IFS=,; echo "${watch[*]}")"
if graph_probe_out="$(ros2 run tactile_common graph_probe wait --nodes "$nodes_csv" \
    --topics "$topics_csv" --watch "$watch_csv" --timeout "$TIMEOUT" 2>&1)"; then
  touch "$RUN/supervisors/up"  # from now on the supervisors restart what exits
  echo "up.sh: all ${#started_names[@]} nodes are up with their topics"
  exit 0
fi
echo "up.sh: $graph_probe_out" >&2
failed=()
for entry in "${watch[@]}"; do
  name="${entry%%=*}"
  proc_running "${entry#*=}" && continue
  failed+=("$name")
  reason="$(python3 -m tactile_common.supervisor exit-reason --run-dir "$RUN" --name "$name")"
  echo "  $name FAILED: $reason; last lines of $RUN/$name.log:" >&2
  tail -n 12 "$RUN/$name.log" | sed 's/^/    | /' >&2
done
if [ ${#failed[@]} -gt 0 ]; then
  give_up "$(IFS=,; echo "${failed[*]}" | sed 's/,/, /g') exited"
fi
give_up "$(tail -n 1 <<<"$graph_probe_out") (every process still runs)"
