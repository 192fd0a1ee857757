#!/usr/bin/env bash
# Table 2 (issues 19 and 24): MLP, NerveNet and CoordiGraph on the seven agents, seeds 0-4, 300k steps. Each run
# trains configs/MODEL/ENV.json, whose ppo section is the agent's one section for all three models (chosen on the
# tuning seeds 100-102; docs/results.md), the graph policies at the benchmark size that run_jobs.sh sets (hidden 64,
# network [64, 64], 4 propagation steps, node hidden 32; CoordiGraph k = 16, NerveNet type embedding 32). The jobs
# go seed by seed, so a campaign stopped part way has whole seeds; each run resumes from its checkpoint if it was
# interrupted and is skipped once it has a summary. Prints the table with the paper's means, the statistics and
# the diagnostics at the end, of the finished runs in OUT_DIR (another campaign's unfinished runs there are noted
# and left out).
# Usage: scripts/experiments/table2.sh [OUT_DIR]   (default runs/table2)
# Environment: SEEDS (default "0 1 2 3 4"), ENVS (default all seven agents), MODELS (default "mlp nervenet
# coordigraph"), STEPS (default 300000), JOBS (default 2 at a time), ARCHIVE=DIR (each finished run's record
# archived into DIR, e.g. ARCHIVE=results/table2), SET="--set KEY=VALUE ..." (overrides after the configs and the
# sizes, on every run), GALLERY=DIR (each CoordiGraph seed-0 run rendered to DIR/<run>.gif as it finishes, e.g.
# GALLERY=docs/gallery), COORDIGRAPH_BIN (default target/release/coordigraph, built). As each CentipedeFour and
# CentipedeSix run finishes it is evaluated at the headings 0/90/180/270 (direction.sh's zero-shot view)
# and its record completed with headings.json, so the evaluation outlives the run directory.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/table2}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
export COORDIGRAPH_BIN=$bin
envs=${ENVS:-$("$bin" envs | awk 'NR > 1 { print $1 }')}
jobs=$(mktemp)
trap 'rm -f "$jobs"' EXIT
for seed in ${SEEDS:-0 1 2 3 4}; do
    for env in $envs; do
        for model in ${MODELS:-coordigraph nervenet mlp}; do
            echo "$env-$model-s$seed $model $env $seed${SET:+ $SET}" >> "$jobs"
        done
    done
done
AFTER_RUN=after_table2_run scripts/experiments/run_jobs.sh "$jobs" "$out"
"$bin" table "$out" --paper --stats --diagnostics
