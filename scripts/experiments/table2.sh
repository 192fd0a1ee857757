#!/usr/bin/env bash
# Our Table 2 at the budget this machine affords: MLP, NerveNet and CoordiGraph on all seven agents, 3 seeds,
# 300k steps (STEPS=… for another), the graph policies at the benchmark size — graph_evidence.sh with ENVS=all,
# into the same folder, so the Hopper and CentipedeFour runs of the learning evidence are reused, and the
# complexity study (the Centipede columns) and the ablations (configs/studies/) compare against these runs.
# Usage: scripts/experiments/table2.sh [OUT_DIR]   (default runs/evidence; resumable; prints the table with the
# paper's means beside ours).
set -euo pipefail
cd "$(dirname "$0")/../.."
ENVS=all TABLE_ARGS=--paper exec scripts/experiments/graph_evidence.sh "${1:-runs/evidence}"
