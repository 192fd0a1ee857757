#!/usr/bin/env bash
# Runs a job file (the fidelity study's tuning runs; Table 2's, written by table2.sh): each line of a job file is
# `NAME MODEL ENV SEED [--set KEY=VALUE ...]`; the run trains `configs/MODEL/ENV.json` at the benchmark graph size
# (hidden 64, network [64,64], 4 propagation steps; CoordiGraph with matrix embedding 16 so no vector channel is
# lost, NerveNet with the same sizes) with the line's overrides after the script's, at STEPS (default 300000)
# steps, one thread each, JOBS (default 2) at a time.
# Runs go to OUT/NAME (resumed from their checkpoint if interrupted, skipped if finished); with ARCHIVE=DIR each
# finished run's record is archived into DIR. Lines starting with # are skipped.
# Usage: scripts/experiments/run_jobs.sh JOBFILE [OUT_DIR]   (default OUT_DIR runs/tuning)
set -euo pipefail
cd "$(dirname "$0")/../.."
jobfile=${1:?usage: run_jobs.sh JOBFILE [OUT_DIR]}
out=${2:-runs/tuning}
steps=${STEPS:-300000}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
mkdir -p "$out"

settings() { # model
    benchmark_size "$1" 32
}
# shellcheck source=scripts/experiments/lib.sh
source scripts/experiments/lib.sh
run_line() { # NAME MODEL ENV SEED OVERRIDES...
    local name=$1 model=$2 env=$3 seed=$4
    shift 4
    local base
    base=$(settings "$model")
    # shellcheck disable=SC2086
    train_run "$out/$name" --config "configs/$model/$env.json" $base --set "ppo.total_steps=$steps" \
        --set run.threads=1 --set "run.seed=$seed" --set run.eval_every=25 "$@"
}
export -f run_line settings benchmark_size train_run
export out steps bin ARCHIVE
# Trailing blanks are stripped: `xargs -L` would join a line ending in a blank with the next one.
grep -v '^\s*#' "$jobfile" | grep -v '^\s*$' | sed 's/[[:space:]]*$//' |
    xargs -P "${JOBS:-2}" -L 1 bash -c 'run_line "$@"' _
