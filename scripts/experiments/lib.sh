# Shared by the experiment scripts (sourced, not run). Expects $bin, the coordigraph binary.

# train_run DIR TRAIN_ARGS...: a run with a summary is done and skipped; one with a checkpoint was interrupted
# and continues from it (bit-identical to an uninterrupted run); otherwise DIR is trained afresh with
# `train TRAIN_ARGS... --out DIR`. The log goes to DIR.log; prints the run's closing line, or fails naming the log.
# With ARCHIVE=RECORDS_DIR, the finished run's record is then archived there (`coordigraph archive`), so it
# outlives the run directory; a run with no directory whose record is already there (finished by an earlier
# session) is done too, and skipped. A run whose lock another process holds (it is being trained: a campaign
# started twice) is left alone, with a line on stderr.
train_run() {
    local dir=$1
    shift
    if [ ! -e "$dir" ] && [ -n "${ARCHIVE:-}" ] && [ -f "$ARCHIVE/$(basename "$dir")/summary.json" ]; then
        return 0
    fi
    if [ ! -f "$dir/summary.json" ]; then
        # Another process training this run holds its lock (`flock` on run.lock, as the binary takes it): leave
        # it alone. Without this check a second campaign would remove the live run's directory below (before
        # its first checkpoint) and both would write into the new one.
        if [ -e "$dir/run.lock" ] && ! flock -n "$dir/run.lock" true; then
            echo "not starting $dir: it is being trained by another process (its run.lock is held)" >&2
            return 0
        fi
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

# job_size MODEL: the graph size of run_jobs.sh's runs (Table 2's and the tuning runs'): the benchmark size with
# NerveNet's node hidden 32, CoordiGraph's.
job_size() {
    benchmark_size "$1" 32
}

# evaluate_headings RUN_DIR [ARCHIVE_DIR]: evaluates a finished run at the four headings 0/90/180/270 (10
# deterministic episodes each, the body turned alike) once, keeping the returns in its headings.json (a run that
# has one is left as it is), then completes its record in ARCHIVE_DIR if one is given.
evaluate_headings() {
    if [ ! -f "$1/headings.json" ]; then
        "$bin" eval --run "$1" --headings 0,90,180,270 --episodes 10 --deterministic --save > "$1.headings.log"
    fi
    if [ -n "${2:-}" ]; then
        "$bin" archive "$1" --into "$2" > /dev/null
    fi
}

# after_direction_run RUN_DIR MODEL ENV SEED: the direction study's runs are evaluated at the four headings as each
# finishes, so that a record archived before the campaign stops still has its headings.json (a record has no
# checkpoint to evaluate later).
after_direction_run() {
    evaluate_headings "$1" "${ARCHIVE:-}"
}

# after_table2_run RUN_DIR MODEL ENV SEED: what Table 2's campaign keeps of a finished run beyond its record,
# done as each run finishes so that it outlives the run directory: the direction study's zero-shot view
# (CentipedeFour and CentipedeSix, every seed) evaluated at the four headings into the run and its record
# ($ARCHIVE), and with GALLERY=DIR each CoordiGraph seed-0 run rendered into the gallery (render_gallery.sh).
after_table2_run() {
    local run=$1 model=$2 env=$3 seed=$4
    case "$env:$seed" in
        centipede_four:* | centipede_six:*) evaluate_headings "$run" "${ARCHIVE:-}" ;;
    esac
    if [ -n "${GALLERY:-}" ] && [ "$model:$seed" = "coordigraph:0" ]; then
        COORDIGRAPH_BIN=$bin OUT=$GALLERY scripts/render_gallery.sh "$run" > /dev/null
    fi
}
