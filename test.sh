#!/usr/bin/env bash
# The test command: installs what it needs, then runs the whole test suite (CI runs exactly this).
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/install-deps.sh
[ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
cargo test --workspace --all-targets --locked "$@"
