#!/usr/bin/env bash
# The direction study (issue 20): MLP, NerveNet and CoordiGraph trained with a random target direction per
# episode, the body starting turned to it (env.settings.direction=random, initial_yaw=match), on CentipedeFour and
# CentipedeSix, seeds 0-2, 300k steps, at Table 2's settings (run_jobs.sh: the agents' configs, the benchmark
# graph size); each run evaluated at headings 0/90/180/270 as soon as it finishes (10 deterministic episodes each,
# the body turned alike; `eval --headings --save` keeps the returns in the run's headings.json, which its record
# gets at once, so a campaign stopped half-way loses no evaluation). The zero-shot view: Table 2's runs
# of the same agents and seeds (trained at heading 0) evaluated the same way, where they exist (or, once their run
# directories are gone, their records in TABLE2_ARCHIVE if those were completed with headings.json). Prints
# `table --headings` over both, the study's runs labelled direction=random (a study run whose directory is gone
# counts through its evaluated record in ARCHIVE; one that another campaign is still training is left out with a
# note, never evaluated half-trained, so two campaigns can share the study's jobs).
# Usage: scripts/experiments/direction.sh [OUT_DIR]   (default runs/studies/direction)
# Environment: SEEDS (default "0 1 2"), ENVS (default "centipede_four centipede_six"), MODELS, STEPS, JOBS,
# SET (as table2.sh), TABLE2 (Table 2's run directory, default runs/table2), ARCHIVE=DIR (each finished study
# run's record, with its headings.json once evaluated, archived into DIR), TABLE2_ARCHIVE=DIR (the evaluated
# Table 2 runs' records completed with their headings.json, e.g. results/table2), COORDIGRAPH_BIN.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/studies/direction}
table2=${TABLE2:-runs/table2}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
export COORDIGRAPH_BIN=$bin
seeds=${SEEDS:-0 1 2}
envs=${ENVS:-centipede_four centipede_six}
models=${MODELS:-coordigraph nervenet mlp}
jobs=$(mktemp)
trap 'rm -f "$jobs"' EXIT
for seed in $seeds; do
    for env in $envs; do
        for model in $models; do
            echo "$env-$model-random-s$seed $model $env $seed --set env.settings.direction=random" \
                "--set env.settings.initial_yaw=match${SET:+ $SET}" >> "$jobs"
        done
    done
done
AFTER_RUN=after_direction_run scripts/experiments/run_jobs.sh "$jobs" "$out"

# shellcheck source=scripts/experiments/lib.sh
source scripts/experiments/lib.sh
runs=()
# add_evaluated RUN ARCHIVE_DIR NOTE: a finished RUN is evaluated at the four headings (once; its record in
# ARCHIVE_DIR completed) and tabled; once its directory is gone, its record in ARCHIVE_DIR is tabled if it was
# evaluated; otherwise NOTE says why there is no row. An unfinished run (another campaign is training it, or its
# training failed) is never evaluated: its newest checkpoint is not the trained policy.
add_evaluated() {
    local run=$1 archive=$2 note=$3
    local record=${archive:+$archive/$(basename "$run")}
    if [ -f "$run/summary.json" ]; then
        evaluate_headings "$run" "$archive"
        runs+=("$run")
    elif [ -n "$record" ] && [ -f "$record/headings.json" ]; then
        runs+=("$record")
    else
        echo "note: $note" >&2
    fi
}
for seed in $seeds; do
    for env in $envs; do
        for model in $models; do
            run=$out/$env-$model-random-s$seed
            add_evaluated "$run" "${ARCHIVE:-}" \
                "$run has not finished (another campaign is training it, or its training failed), so no row for it"
            zero_shot=$table2/$env-$model-s$seed
            add_evaluated "$zero_shot" "${TABLE2_ARCHIVE:-}" \
                "no Table 2 run $zero_shot (scripts/experiments/table2.sh) nor an evaluated record of it, so no zero-shot row for it"
        done
    done
done
if [ ${#runs[@]} -eq 0 ]; then
    echo "note: no finished run to table yet" >&2
    exit 0
fi
"$bin" table "${runs[@]}" --headings --variant env.settings.direction
