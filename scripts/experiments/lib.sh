# Shared by the experiment scripts (sourced, not run). Expects $bin, the coordigraph binary.

# train_run DIR TRAIN_ARGS...: a run with a summary is done and skipped; one with a checkpoint was interrupted
# and continues from it (bit-identical to an uninterrupted run); otherwise DIR is trained afresh with
# `train TRAIN_ARGS... --out DIR`. The log goes to DIR.log; prints the run's closing line, or fails naming the log.
# With ARCHIVE=RECORDS_DIR, the finished run's record is then archived there (`coordigraph archive`), so it
# outlives the run directory.
train_run() {
    local dir=$1
    shift
    if [ ! -f "$dir/summary.json" ]; then
        local status=0
        if [ -f "$dir/checkpoints/latest.ckpt" ]; then
            "$bin" train --resume "$dir" >> "$dir.log" 2>&1 || status=$?
        else
            rm -rf "$dir"
            "$bin" train "$@" --out "$dir" > "$dir.log" 2>&1 || status=$?
        fi
        if [ "$status" -ne 0 ]; then
            echo "training $dir failed (exit $status); the end of $dir.log:" >&2
            tail -5 "$dir.log" >&2
            return "$status"
        fi
        tail -2 "$dir.log" | head -1
    fi
    if [ -n "${ARCHIVE:-}" ]; then
        "$bin" archive "$dir" --into "$ARCHIVE" > /dev/null
    fi
}

# benchmark_size MODEL NERVENET_NODE_HIDDEN: the `--set` overrides of the benchmark graph size (hidden 64, network
# [64, 64], 4 propagation steps; CoordiGraph k = 16 and node hidden 32, NerveNet type embedding 32 and the given
# node hidden; nothing for the MLP).
benchmark_size() {
    local graph="--set policy.hidden=64 --set policy.network=[64,64] --set policy.propagation_steps=4"
    case $1 in
        mlp) echo "" ;;
        nervenet) echo "$graph --set policy.type_embedding=32 --set policy.node_hidden=$2" ;;
        coordigraph) echo "$graph --set policy.matrix_embedding=16 --set policy.node_hidden=32" ;;
        *) echo "unknown model '$1'" >&2; return 2 ;;
    esac
}
