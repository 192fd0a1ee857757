#!/usr/bin/env bash
# Stops the daemons that scripts/slurm/start-local.sh STATE_DIR started, by their pid files (munged only if that
# script started it). Safe to call more than once, and on a cluster that never came up.
set -uo pipefail

if [ $# -lt 1 ]; then
    echo "usage: $0 STATE_DIR" >&2
    exit 2
fi
state_dir=$1
for name in slurmd slurmctld munged; do
    pid_file="$state_dir/$name.pid"
    [ -f "$pid_file" ] || continue
    pid=$(cat "$pid_file")
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
        kill "$pid"
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
    fi
    rm -f "$pid_file"
done
exit 0
