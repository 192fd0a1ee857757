#!/usr/bin/env bash
# Regenerates tests/fixtures/originals/ from the original MJCF models (docs/sources.md §9):
#   SHA256SUMS     the sha256 of each original file
#   <model>.json   what MuJoCo compiles of it, and a CRC-32 of its state after each step of a fixed run
# tests/suite/models.rs compares our models/*.xml against these facts, so the tests need no originals.
#
# Usage: scripts/originals/make_facts.sh DIR
#        scripts/originals/make_facts.sh --gymnasium DIR
#   DIR          a folder holding the seven originals: hopper.xml, walker2d.xml, half_cheetah.xml, humanoid.xml
#                (from gymnasium's wheel) and CentipedeFour.xml, CentipedeSix.xml, CentipedeTen.xml (made by
#                NerveNet's generator)
#   --gymnasium  take the four gym files from the gymnasium package installed for `python3` (PYTHON overrides);
#                DIR then needs only the three Centipede files
set -euo pipefail

die() { echo "make_facts.sh: ERROR: $*" >&2; exit 1; }
usage() { sed -n '2,13p' "$0"; }

GYM=0
DIR=""
for arg in "$@"; do
  case "$arg" in
    --gymnasium) GYM=1 ;;
    -h|--help) usage; exit 0 ;;
    -*) die "unknown option $arg (see --help)" ;;
    *) [[ -z "$DIR" ]] || die "one folder only (got $DIR and $arg)"; DIR="$arg" ;;
  esac
done
[[ -n "$DIR" ]] || { usage >&2; die "name the folder of originals"; }
[[ -d "$DIR" ]] || die "$DIR is not a folder"
DIR="$(cd "$DIR" && pwd)"

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO_ROOT="$(cd "$SCRIPT_DIR/../.." && pwd)"
OUT="$REPO_ROOT/tests/fixtures/originals"
GYM_FILES=(hopper.xml walker2d.xml half_cheetah.xml humanoid.xml)
CENTIPEDE_FILES=(CentipedeFour.xml CentipedeSix.xml CentipedeTen.xml)

STAGE="$(mktemp -d)"
trap 'rm -rf "$STAGE"' EXIT

if [[ "$GYM" == 1 ]]; then
  PY="${PYTHON:-python3}"
  ASSETS="$("$PY" -c 'import os, gymnasium.envs.mujoco as m; print(os.path.join(os.path.dirname(m.__file__), "assets"))')" \
    || die "$PY cannot import gymnasium.envs.mujoco: install gymnasium (e.g. 'pip install gymnasium==1.0.0') or name a folder with all seven files"
  VERSION="$("$PY" -c 'import gymnasium; print(gymnasium.__version__)')"
  echo "== gym files from gymnasium $VERSION: $ASSETS"
  for f in "${GYM_FILES[@]}"; do
    [[ -f "$ASSETS/$f" ]] || die "gymnasium has no $ASSETS/$f"
    cp "$ASSETS/$f" "$STAGE/$f"
  done
else
  for f in "${GYM_FILES[@]}"; do
    [[ -f "$DIR/$f" ]] || die "$DIR has no $f (or use --gymnasium to take it from an installed gymnasium)"
    cp "$DIR/$f" "$STAGE/$f"
  done
fi
for f in "${CENTIPEDE_FILES[@]}"; do
  [[ -f "$DIR/$f" ]] || die "$DIR has no $f (NerveNet's generator makes it: environments/centipede_generator.py)"
  cp "$DIR/$f" "$STAGE/$f"
done

mkdir -p "$OUT"
if [[ -f "$OUT/SHA256SUMS" ]] && ! (cd "$STAGE" && sha256sum --quiet -c "$OUT/SHA256SUMS" >/dev/null 2>&1); then
  echo "== note: these originals differ from the ones the committed facts were made from:"
  (cd "$STAGE" && sha256sum -c "$OUT/SHA256SUMS" 2>&1 | grep -v ': OK$' || true)
fi
(cd "$STAGE" && sha256sum "${GYM_FILES[@]}" "${CENTIPEDE_FILES[@]}") > "$OUT/SHA256SUMS"
echo "== wrote $OUT/SHA256SUMS"

cd "$REPO_ROOT"
COORDIGRAPH_ORIGINALS="$STAGE" cargo test --test suite -- --ignored --exact models::write_original_facts
echo "== done; compare with 'git diff --stat tests/fixtures/originals'"
