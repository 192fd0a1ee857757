#!/usr/bin/env bash
# Learning evidence for issue 4: MLP, NerveNet and CoordiGraph on Hopper and CentipedeFour, 3 seeds each, at a
# common step budget, two runs at a time with one thread each (results do not depend on the thread count).
# The graph policies run at the benchmark size (hidden 64, 4 propagation steps, network [64, 64]; CoordiGraph
# with a matrix embedding of 16 (the least power of two keeping all 7 vector channels beside g and d) and node
# hidden 32), not the paper's, so they fit this 2-core machine.
# Usage: scripts/experiments/graph_evidence.sh [OUT_DIR]   (default runs/evidence; STEPS=… sets the budget,
# default 300000; an interrupted run resumes from its latest checkpoint; MODELS="mlp nervenet" and ENVS=hopper run
# a subset, ENVS=all the seven agents (the earlier Table 2); JOBS=1 runs one at a time; TABLE_ARGS=--paper
# adds the paper's numbers; SET="--set KEY=VALUE ..." adds overrides to every new run, after the script's own;
# ARCHIVE=DIR archives each finished run's record into DIR, e.g. ARCHIVE=results/evidence).
# Skips runs that already have a summary; prints the table at the end.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=${1:-runs/evidence}
steps=${STEPS:-300000}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
mkdir -p "$out"

settings() { # model
    benchmark_size "$1" 64
}

jobs=()
envs=${ENVS:-hopper centipede_four}
# "all": every registered agent, as `coordigraph envs` lists them (the seven of Table 2).
[ "$envs" = all ] && envs=$("$bin" envs | awk 'NR > 1 { print $1 }')
for env in $envs; do
    for model in ${MODELS:-mlp nervenet coordigraph}; do
        for seed in 0 1 2; do jobs+=("$env $model $seed"); done
    done
done

# shellcheck source=scripts/experiments/lib.sh
source scripts/experiments/lib.sh
run_one() { # env model seed
    # shellcheck disable=SC2046,SC2086
    train_run "$out/$1-$2-s$3" --config "configs/$2/$1.json" $(settings "$2") --set "ppo.total_steps=$steps" \
        --set run.threads=1 --set "run.seed=$3" --set run.eval_every=25 ${SET:-}
}
export -f run_one settings benchmark_size train_run
export out steps bin SET ARCHIVE
printf '%s\n' "${jobs[@]}" | xargs -P "${JOBS:-2}" -L 1 bash -c 'run_one $0 $1 $2'
# shellcheck disable=SC2086
"$bin" table "$out" ${TABLE_ARGS:-}
