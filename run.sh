#!/usr/bin/env bash
# The main job: installs what it needs, builds the release binary, trains the default config
# (configs/default.json: the MLP baseline on Hopper, 1M steps) and prints the results table.
# Extra arguments go to `coordigraph train`, e.g. `./run.sh --set ppo.total_steps=200000`.
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/install-deps.sh
[ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
cargo build --release --locked
bin="${CARGO_TARGET_DIR:-target}/release/coordigraph"
out="runs/default-$(date +%Y%m%d-%H%M%S)"
"$bin" train --config configs/default.json --out "$out" "$@"
"$bin" table "$out"
