#!/usr/bin/env bash
# The main job: installs what it needs, builds the release binary, lists the agents and runs the environment
# benchmark (raw mj_step rate vs environment step rate, 1 and 2 threads).
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/install-deps.sh
[ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
cargo build --release --locked
./target/release/coordigraph envs
./target/release/coordigraph bench env "$@"
