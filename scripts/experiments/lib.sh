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
