#!/usr/bin/env bash
# PPO training throughput of each policy on Hopper and CentipedeSix (`coordigraph bench train`: training steps/s
# against the raw environment rate of the same setup, one run each), with the shipped configs (the paper's
# sizes for the graph policies) and at the benchmark size the learning evidence uses.
# Usage: scripts/bench/train_policies.sh   (ITERATIONS=2 timed PPO iterations per line; COORDIGRAPH_BIN)
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
iterations=${ITERATIONS:-2}
graph="--set policy.hidden=64 --set policy.network=[64,64] --set policy.propagation_steps=4"
small() { # model → the benchmark-size overrides of graph_evidence.sh
    case $1 in
        nervenet) echo "$graph --set policy.type_embedding=32 --set policy.node_hidden=64" ;;
        coordigraph) echo "$graph --set policy.matrix_embedding=16 --set policy.node_hidden=32" ;;
    esac
}
for env in hopper centipede_six; do
    for model in mlp nervenet coordigraph; do
        echo "== $model on $env, configs/$model/$env.json"
        "$bin" bench train --config "configs/$model/$env.json" --iterations "$iterations"
        if [ "$model" != mlp ]; then
            echo "== $model on $env, benchmark size"
            # shellcheck disable=SC2046
            "$bin" bench train --config "configs/$model/$env.json" $(small "$model") --iterations "$iterations"
        fi
    done
done
