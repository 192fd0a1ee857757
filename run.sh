#!/usr/bin/env bash
# The main job: installs what it needs, builds the release binary, trains the paper's model (CoordiGraph) on
# Hopper with configs/default.json (300k steps at the benchmark graph size: hidden 64, network [64, 64], 4
# propagation steps, node hidden 32, matrix embedding 16, a critic network of its own; PPO with CleanRL's settings
# plus early stopping at an epoch KL of 0.02: the fair comparison's settings, docs/results.md), prints its result
# beside the paper's numbers and our committed records of the three models on Hopper, and renders one episode to
# a video in the run directory. Extra arguments go to `coordigraph train`, e.g. `./run.sh --set ppo.total_steps=100000`.
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/install-deps.sh
[ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/coordigraph"
out="runs/main-$(date +%Y%m%d-%H%M%S)"
"$bin" train --config configs/default.json --out "$out" "$@"
echo
echo "This run beside the paper's Table 2 (Hopper):"
"$bin" table "$out" --paper
echo
if compgen -G "results/table2/hopper-*/summary.json" > /dev/null; then
    echo "Our committed Table 2 records on Hopper (300k steps, the same settings for the three models, docs/results.md):"
    "$bin" table results/table2/hopper-*/ --paper
else
    echo "Our committed records on Hopper (300k steps, seeds 0-2; earlier, unequal PPO settings, docs/results.md):"
    "$bin" table results/evidence/hopper-*/ --paper
fi
if "$bin" render --run "$out" --episodes 1 --seconds 5 --out "$out/episode.mp4"; then
    echo "video of one deterministic episode: $out/episode.mp4"
else
    echo "no video: rendering needs Mesa's OSMesa and ffmpeg (scripts/install-deps.sh installs them)"
fi
