# Source me: puts the workspace's Python, ROS 2 Jazzy and the built packages
# on this shell. Usage: source tactile_ws/env.sh
_tactile_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
if [ ! -f "$_tactile_root/install/setup.bash" ]; then
  echo "tactile_ws/env.sh: workspace not built; run tactile_ws/setup.sh first" >&2
  return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_tactile_root/.venv"
case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac
# The PyPI ROS wheels live in the venv; a full ROS install sets its own prefix.
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
esac
# colcon's setup scripts read unset variables: allow that even from `set -u` scripts.
case $- in *u*) _tactile_nounset=1; set +u ;; *) _tactile_nounset=0 ;; esac
# shellcheck disable=SC1091
source "$_tactile_root/install/setup.bash"
[ "$_tactile_nounset" = 1 ] && set -u
unset _tactile_nounset
# Keep DDS discovery on this machine unless the user chose otherwise (a lab
# with the robot on another host sets SUBNET).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Without ros2cli (PyPI wheels), the project's own minimal ros2 serves the verbs.
if ! command -v ros2 >/dev/null 2>&1 || [ "$(command -v ros2)" = "$_tactile_root/tactile_ws/bin/ros2" ]; then
  case ":$PATH:" in *":$_tactile_root/tactile_ws/bin:"*) ;; *) export PATH="$_tactile_root/tactile_ws/bin:$PATH" ;; esac
fi
export TACTILE_WS_ROOT="$_tactile_root"
unset _tactile_root
