#!/usr/bin/env bash
# Generates the reference fixtures for the Rust environments' parity tests:
#   tests/fixtures/parity/<env>.json
# It builds (once) a Python 3.10 venv at target/parity-venv with pinned packages,
# makes the venv's `mujoco` bindings run on Debian's libmujoco.so.2.2.2 (the
# library the Rust crate links) instead of the wheel's bundled AVX build, and
# runs make_fixtures.py. See scripts/parity/README.md.
#
# Usage: scripts/parity/make_fixtures.sh [--avx-compare]
#   --avx-compare  also rerun every case on the wheel's own (AVX) libmujoco and
#                  print how far it drifts from the Debian-library fixtures
#                  (output in target/parity-avx/, not committed).
# Environment overrides:
#   PARITY_PYTHON      Python 3.10 interpreter   (default /root/.pyenv/versions/3.10.13/bin/python3, then python3.10)
#   PARITY_MODELS_DIR  original MJCF models (required): a folder with NerveNet's CentipedeFour/Six/Ten.xml, and
#                      optionally gymnasium's four XMLs (else read from the venv's gymnasium 1.0.0); every file is
#                      checked against tests/fixtures/originals/SHA256SUMS (docs/sources.md §9)
#   PARITY_DEBIAN_LIB  Debian's libmujoco        (default /usr/lib/x86_64-linux-gnu/libmujoco.so.2.2.2)
set -euo pipefail

AVX_COMPARE=0
for arg in "$@"; do
  case "$arg" in
    --avx-compare) AVX_COMPARE=1 ;;
    -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
    *) echo "make_fixtures.sh: unknown argument: $arg" >&2; exit 2 ;;
  esac
done

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO_ROOT="$(cd "$SCRIPT_DIR/../.." && pwd)"
VENV="$REPO_ROOT/target/parity-venv"
OUT_DIR="$REPO_ROOT/tests/fixtures/parity"
PY310="${PARITY_PYTHON:-}"
if [[ -z "$PY310" ]]; then
  for candidate in /root/.pyenv/versions/3.10.13/bin/python3 "$(command -v python3.10 || true)"; do
    if [[ -n "$candidate" && -x "$candidate" ]]; then PY310="$candidate"; break; fi
  done
fi
DEBIAN_LIB="${PARITY_DEBIAN_LIB:-/usr/lib/x86_64-linux-gnu/libmujoco.so.2.2.2}"

[[ -n "${PARITY_MODELS_DIR:-}" ]] || {
  echo "make_fixtures.sh: ERROR: set PARITY_MODELS_DIR to a folder holding NerveNet's CentipedeFour.xml, CentipedeSix.xml and CentipedeTen.xml (docs/sources.md §9)" >&2
  exit 1
}
PARITY_MODELS_DIR="$(cd "$PARITY_MODELS_DIR" && pwd)"
export PARITY_MODELS_DIR
export PARITY_SHA256SUMS="$REPO_ROOT/tests/fixtures/originals/SHA256SUMS"

# Pinned packages. mujoco 2.2.2 is the version Debian 12 ships (and the Rust crate
# links); gymnasium 1.0.0 is the release the original models were taken from and its
# v4 envs run on mujoco 2.2.2 (its metadata asks for mujoco>=2.1.5 only via extras).
# Everything is installed with --no-deps so nothing newer can be pulled in.
PINS=(
  "mujoco==2.2.2"
  "absl-py==2.5.1"
  "glfw==2.11.1"
  "PyOpenGL==3.1.10"
  "numpy==1.26.4"
  "gymnasium==1.0.0"
  "cloudpickle==3.1.3"
  "typing_extensions==4.16.0"
  "Farama-Notifications==0.0.6"
  "imageio==2.38.0"
  "pillow==12.3.0"
)

die() { echo "make_fixtures.sh: ERROR: $*" >&2; exit 1; }

[[ -n "$PY310" && -x "$PY310" ]] || die "Python 3.10 not found${PY310:+ at $PY310} (the mujoco==2.2.2 wheel used here is cp310). Install it with pyenv ('pyenv install 3.10.13') or set PARITY_PYTHON to a Python 3.10 interpreter."
"$PY310" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 10) else 1)' \
  || die "$PY310 is not Python 3.10 ($("$PY310" --version 2>&1))"
[[ -f "$DEBIAN_LIB" ]] || die "Debian's MuJoCo library $DEBIAN_LIB is missing: run 'apt-get install libmujoco-dev' (Debian 12 ships 2.2.2)."
[[ -d "$PARITY_MODELS_DIR" ]] || die "original models not found at $PARITY_MODELS_DIR (set PARITY_MODELS_DIR)"

# --- venv (reused when present and complete) --------------------------------
STAMP="$VENV/.parity-pins"
WANT_STAMP="$(printf '%s\n' "${PINS[@]}")"
if [[ ! -x "$VENV/bin/python" ]]; then
  echo "== creating venv $VENV"
  mkdir -p "$(dirname "$VENV")"
  "$PY310" -m venv "$VENV"
fi
if [[ ! -f "$STAMP" ]] || [[ "$(cat "$STAMP")" != "$WANT_STAMP" ]]; then
  echo "== installing pinned packages into $VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps "${PINS[@]}"
  "$VENV/bin/python" -m pip check
  printf '%s\n' "${PINS[@]}" > "$STAMP"
else
  echo "== reusing venv $VENV"
fi

# --- point the bindings at Debian's libmujoco --------------------------------
MJ_DIR="$("$VENV/bin/python" - <<'EOF'
import importlib.util, os
spec = importlib.util.find_spec("mujoco")
print(os.path.dirname(spec.origin))
EOF
)"
BUNDLED="$MJ_DIR/libmujoco.so.2.2.2"
WHEEL_COPY="$MJ_DIR/libmujoco.so.2.2.2.wheel-avx"
if [[ -L "$BUNDLED" ]] && [[ "$(readlink -f "$BUNDLED")" == "$(readlink -f "$DEBIAN_LIB")" ]]; then
  echo "== $BUNDLED already -> $DEBIAN_LIB"
else
  if [[ -e "$BUNDLED" && ! -L "$BUNDLED" ]]; then
    # keep the wheel's own library for --avx-compare
    mv -f "$BUNDLED" "$WHEEL_COPY"
  else
    rm -f "$BUNDLED"
  fi
  ln -s "$DEBIAN_LIB" "$BUNDLED"
  echo "== $BUNDLED -> $DEBIAN_LIB (wheel's library kept as $(basename "$WHEEL_COPY"))"
fi

# --- generate ----------------------------------------------------------------
# make_fixtures.py itself checks /proc/self/maps and refuses to run on any other library.
unset LD_PRELOAD
echo "== generating fixtures into $OUT_DIR"
"$VENV/bin/python" "$SCRIPT_DIR/make_fixtures.py" --out "$OUT_DIR" --expect-lib "$DEBIAN_LIB" --lib-label "Debian"

if [[ "$AVX_COMPARE" == 1 ]]; then
  [[ -f "$WHEEL_COPY" ]] || die "wheel library copy $WHEEL_COPY missing (delete $VENV and rerun)"
  AVX_OUT="$REPO_ROOT/target/parity-avx"
  echo "== rerunning on the wheel's AVX library into $AVX_OUT"
  # LD_PRELOAD by path: the loaded object has soname libmujoco.so.2.2.2, so the bindings'
  # NEEDED entry binds to it instead of the symlink; the Python side verifies this.
  LD_PRELOAD="$WHEEL_COPY" "$VENV/bin/python" "$SCRIPT_DIR/make_fixtures.py" \
    --out "$AVX_OUT" --expect-lib "$WHEEL_COPY" --lib-label "PyPI wheel, AVX"
  "$VENV/bin/python" "$SCRIPT_DIR/make_fixtures.py" --compare "$OUT_DIR" "$AVX_OUT"
fi
echo "== done"
