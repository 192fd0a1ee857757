#!/usr/bin/env bash
# Regenerates tests/fixtures/rliable/scores.json: the numbers of Python's rliable (Agarwal et al., NeurIPS 2021) on
# a fixed small score matrix, which tests/suite/stats_rliable.rs matches with our statistics (docs/statistics.md).
# Runs scripts/bench/rliable_fixture.py in the bench venv (target/bench-venv, made by scripts/bench/setup-python.sh),
# installing rliable==1.2.0 into it first if it is missing.
#
# Usage: scripts/bench/rliable-fixture.sh
# Environment overrides:
#   RLIABLE_PYTHON   an interpreter that already has rliable 1.2.0 (e.g. a small venv of its own), instead of the
#                    bench venv
set -euo pipefail

case "${1:-}" in
  -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
  "") ;;
  *) echo "rliable-fixture.sh: unknown argument: $1" >&2; exit 2 ;;
esac

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO_ROOT="$(cd "$SCRIPT_DIR/../.." && pwd)"
OUT="$REPO_ROOT/tests/fixtures/rliable/scores.json"

PYTHON="${RLIABLE_PYTHON:-}"
if [[ -z "$PYTHON" ]]; then
  VENV="$REPO_ROOT/target/bench-venv"
  [[ -x "$VENV/bin/python" ]] || "$SCRIPT_DIR/setup-python.sh"
  PYTHON="$VENV/bin/python"
  if ! "$PYTHON" -c 'import rliable' 2>/dev/null; then
    echo "== installing rliable==1.2.0 into $VENV"
    "$PYTHON" -m pip install --quiet --disable-pip-version-check "rliable==1.2.0"
  fi
fi
"$PYTHON" -c 'import rliable' 2>/dev/null \
  || { echo "rliable-fixture.sh: ERROR: $PYTHON has no rliable (pip install rliable==1.2.0)" >&2; exit 1; }
mkdir -p "$(dirname "$OUT")"
"$PYTHON" "$SCRIPT_DIR/rliable_fixture.py" "$OUT"
