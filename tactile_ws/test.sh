#!/usr/bin/env bash
# The test command: set up the workspace if it is missing or stale, then run
# the whole pytest suite (tests/). Extra arguments go to pytest, e.g.
#   tactile_ws/test.sh tests/foundation -k cli
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tactile_ws/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/tactile_ws/env.sh"
cd "$ROOT"
exec python -m pytest "$@"
