#!/usr/bin/env bash
# Runs a job file (the fidelity study's tuning runs; Table 2's, written by table2.sh): each line of a job file is
# `NAME MODEL ENV SEED [--set KEY=VALUE ...]`; the run trains `configs/MODEL/ENV.json` at the benchmark graph size
# (hidden 64, network [64,64], 4 propagation steps; CoordiGraph with matrix embedding 16 so no vector channel is
# lost, NerveNet with the same sizes) with the line's overrides after the script's, at STEPS (default 300000)
# steps, one thread each, JOBS (default 2) at a time.
# Runs go to OUT/NAME (resumed from their checkpoint if interrupted, skipped if finished or being trained by
# another process); with ARCHIVE=DIR each
# finished run's record is archived into DIR, and a run whose record is there but whose directory is gone is
# skipped. With AFTER_RUN=FUNCTION (a function of lib.sh, e.g. after_table2_run) each finished run is handed to
# `FUNCTION RUN_DIR MODEL ENV SEED` after it is archived. Lines starting with # are skipped. To wind a campaign down (say, before the machine goes away), `touch OUT/STOP`: no further job starts,
# the running ones finish and are archived; remove the file and run the same command again to go on.
# Usage: scripts/experiments/run_jobs.sh JOBFILE [OUT_DIR]   (default OUT_DIR runs/tuning)
set -euo pipefail
cd "$(dirname "$0")/../.."
jobfile=${1:?usage: run_jobs.sh JOBFILE [OUT_DIR]}
out=${2:-runs/tuning}
steps=${STEPS:-300000}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
mkdir -p "$out"

# shellcheck source=scripts/experiments/lib.sh
source scripts/experiments/lib.sh
run_line() { # NAME MODEL ENV SEED OVERRIDES...
    local name=$1 model=$2 env=$3 seed=$4
    shift 4
    if [ -e "$out/STOP" ]; then
        echo "not starting $name: $out/STOP exists (remove it to go on)" >&2
        return 0
    fi
    local base
    base=$(job_size "$model")
    # shellcheck disable=SC2086
    train_run "$out/$name" --config "configs/$model/$env.json" $base --set "ppo.total_steps=$steps" \
        --set run.threads=1 --set "run.seed=$seed" --set run.eval_every=25 "$@" || return
    if [ -n "${AFTER_RUN:-}" ] && [ -f "$out/$name/summary.json" ]; then
        "$AFTER_RUN" "$out/$name" "$model" "$env" "$seed"
    fi
}
export -f run_line job_size benchmark_size train_run evaluate_headings after_direction_run after_table2_run
export out steps bin ARCHIVE AFTER_RUN GALLERY
# Trailing blanks are stripped: `xargs -L` would join a line ending in a blank with the next one.
grep -v '^\s*#' "$jobfile" | grep -v '^\s*$' | sed 's/[[:space:]]*$//' |
    xargs -P "${JOBS:-2}" -L 1 bash -c 'run_line "$@"' _
