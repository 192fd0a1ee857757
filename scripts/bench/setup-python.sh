#!/usr/bin/env bash
# Builds (once) the Python venv that the same-run comparisons against the Python reference implementations use:
#   coordigraph bench train --compare-sb3     (Stable-Baselines3 PPO on gymnasium's Hopper-v4)
#   coordigraph bench policy                  (our NerveNet and CoordiGraph written in PyTorch)
# The venv is target/bench-venv. It pins PyTorch, Stable-Baselines3, gymnasium and MuJoCo's Python bindings, and
# points the bindings at Debian's libmujoco.so.2.2.2 — the library our binary links — so both sides of the
# comparison step the same simulator build. See scripts/bench/python/README.md.
#
# Usage: scripts/bench/setup-python.sh [--force]
#   --force   reinstall the pinned packages even if the venv's stamp says they are there
# Environment overrides:
#   BENCH_PYTHON       Python 3.10 interpreter   (default /root/.pyenv/versions/3.10.13/bin/python3, then python3.10)
#   BENCH_DEBIAN_LIB   Debian's libmujoco        (default /usr/lib/x86_64-linux-gnu/libmujoco.so.2.2.2)
set -euo pipefail

FORCE=0
for arg in "$@"; do
  case "$arg" in
    --force) FORCE=1 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "setup-python.sh: unknown argument: $arg" >&2; exit 2 ;;
  esac
done

SCRIPT_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO_ROOT="$(cd "$SCRIPT_DIR/../.." && pwd)"
VENV="$REPO_ROOT/target/bench-venv"
DEBIAN_LIB="${BENCH_DEBIAN_LIB:-/usr/lib/x86_64-linux-gnu/libmujoco.so.2.2.2}"

die() { echo "setup-python.sh: ERROR: $*" >&2; exit 1; }

# Python 3.10: mujoco==2.2.2 (the MuJoCo version Debian 12 ships and our crate links) has wheels up to cp310 only.
PY310="${BENCH_PYTHON:-}"
if [[ -z "$PY310" ]]; then
  for candidate in /root/.pyenv/versions/3.10.13/bin/python3 "$(command -v python3.10 || true)"; do
    if [[ -n "$candidate" && -x "$candidate" ]]; then PY310="$candidate"; break; fi
  done
fi
[[ -n "$PY310" && -x "$PY310" ]] || die "no Python 3.10 found (mujoco==2.2.2 ships cp310 wheels only): install one or set BENCH_PYTHON"
"$PY310" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 10) else 1)' \
  || die "$PY310 is not Python 3.10 ($("$PY310" --version 2>&1))"
[[ -f "$DEBIAN_LIB" ]] || die "Debian's MuJoCo library $DEBIAN_LIB is missing: run 'apt-get install libmujoco-dev'"

# Top-level pins; pip resolves their dependencies. PyPI's Linux torch wheel is the CUDA build: its CUDA libraries
# (nvidia-*, cuda-toolkit, triton; about 3 GB) are required at import time even on a CPU-only machine, so they
# are installed too. Only the CPU kernels run (torch's CPU kernels are the same in the CUDA and CPU builds).
PINS=(
  "torch==2.14.1"
  "stable-baselines3==2.9.2"
  "gymnasium==1.0.0"
  "mujoco==2.2.2"
  "numpy==1.26.4"
  "imageio==2.38.0"
)

STAMP="$VENV/.bench-pins"
WANT_STAMP="$(printf '%s\n' "${PINS[@]}")"
if [[ ! -x "$VENV/bin/python" ]]; then
  echo "== creating venv $VENV with $PY310"
  mkdir -p "$(dirname "$VENV")"
  "$PY310" -m venv "$VENV"
fi
if [[ "$FORCE" == 1 ]] || [[ ! -f "$STAMP" ]] || [[ "$(cat "$STAMP")" != "$WANT_STAMP" ]]; then
  echo "== installing ${PINS[*]} (with torch's CUDA dependencies) into $VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check "${PINS[@]}"
  "$VENV/bin/python" -m pip check
  printf '%s\n' "${PINS[@]}" > "$STAMP"
else
  echo "== reusing venv $VENV (pins unchanged)"
fi

# --- point the bindings at Debian's libmujoco (as scripts/parity does) -------------------------------------------
MJ_DIR="$("$VENV/bin/python" -c 'import importlib.util, os; print(os.path.dirname(importlib.util.find_spec("mujoco").origin))')"
BUNDLED="$MJ_DIR/libmujoco.so.2.2.2"
WHEEL_COPY="$MJ_DIR/libmujoco.so.2.2.2.wheel-avx"
if [[ -L "$BUNDLED" ]] && [[ "$(readlink -f "$BUNDLED")" == "$(readlink -f "$DEBIAN_LIB")" ]]; then
  echo "== $BUNDLED already -> $DEBIAN_LIB"
else
  if [[ -e "$BUNDLED" && ! -L "$BUNDLED" ]]; then
    mv -f "$BUNDLED" "$WHEEL_COPY"   # kept, for timing the wheel's AVX build by LD_PRELOAD
  else
    rm -f "$BUNDLED"
  fi
  ln -s "$DEBIAN_LIB" "$BUNDLED"
  echo "== $BUNDLED -> $DEBIAN_LIB (the wheel's own library kept as $(basename "$WHEEL_COPY"))"
fi

# --- smoke check -------------------------------------------------------------------------------------------------
"$VENV/bin/python" - <<'EOF'
import torch, stable_baselines3, gymnasium, mujoco
torch.set_num_threads(2)
x = torch.randn(8, 8, requires_grad=True)
(x @ x).sum().backward()
env = gymnasium.make("Hopper-v4")
env.reset(seed=0)
env.step(env.action_space.sample())
print(f"== ok: torch {torch.__version__} (CPU), stable-baselines3 {stable_baselines3.__version__}, "
      f"gymnasium {gymnasium.__version__}, mujoco {mujoco.__version__}")
EOF
echo "== venv size: $(du -sh "$VENV" | cut -f1)"
