#!/usr/bin/env bash
# The MLP baseline at 1M steps: Hopper and Walker2d with 3 seeds each, the other five agents with seed 0.
# Usage: scripts/experiments/mlp_1m.sh [OUT_DIR]   (default runs/mlp-1m); skips runs that already have a summary
# and resumes interrupted ones from their latest checkpoint.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/mlp-1m}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
mkdir -p "$out"
# shellcheck source=scripts/experiments/lib.sh
source scripts/experiments/lib.sh
run() { # env seed
    train_run "$out/$1-s$2" --config "configs/mlp/$1.json" --set "run.seed=$2"
}
for seed in 0 1 2; do run hopper "$seed"; run walker2d "$seed"; done
for env in half_cheetah centipede_four humanoid centipede_six centipede_ten; do run "$env" 0; done
"$bin" table "$out"
