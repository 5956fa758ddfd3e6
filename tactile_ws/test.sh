#!/usr/bin/env bash
# The test command: set up the workspace if it is missing or stale, lint the tree with ruff
# (ruff.toml: line length 99), then run the pytest suite (tests/). Extra arguments go to
# pytest, e.g.
#   tactile_ws/test.sh tests/foundation -k cli
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$ROOT/tactile_ws/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/tactile_ws/env.sh"
cd "$ROOT"
LINTED=(src tests benchmarks)
if ! ruff check --quiet "${LINTED[@]}"; then
    echo "test.sh: lint failed: ruff check ${LINTED[*]} (fix the findings above; many are fixed" \
        "by 'ruff check --fix')" >&2
    exit 1
fi
if ! ruff format --check --quiet "${LINTED[@]}"; then
    echo "test.sh: lint failed: ruff format --check ${LINTED[*]} (run 'ruff format" \
        "${LINTED[*]}' to reformat the files listed above)" >&2
    exit 1
fi
echo "test.sh: lint ok (ruff check and ruff format --check on ${LINTED[*]})"
exec python -m pytest "$@"
