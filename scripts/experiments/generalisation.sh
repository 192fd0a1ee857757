#!/usr/bin/env bash
# The paper's generalisation study: graph policies trained on CentipedeFour, evaluated zero-shot on CentipedeSix and
# CentipedeTen (`eval --env`), and fine-tuned there for FT_STEPS (`run.init_from`) beside training from scratch for
# the same budget. The MLP reads a flat observation whose size grows with the legs, so it cannot transfer: its rows
# give the MLP trained from scratch on CentipedeSix and CentipedeTen for the same budget, the baseline to beat.
# Sources: the finished CentipedeFour graph runs of Table 2 / the learning evidence (300k steps, benchmark size), i.e.
#   scripts/experiments/graph_evidence.sh   (ENVS=all for all seven agents; it writes runs/evidence)
# Usage: scripts/experiments/generalisation.sh [--table] [EVIDENCE_DIR] [OUT_DIR]
#   (defaults runs/evidence, runs/generalisation; FT_STEPS=100000; JOBS=2 runs at a time; COORDIGRAPH_BIN;
#   ARCHIVE=DIR archives each finished fine-tune/scratch run's record into DIR, and the zero-shot values too).
# Finished fine-tune/scratch runs are skipped, so a rerun completes an interrupted study. Prints a Markdown table:
# each model's seeds and their mean ± std (the unrounded values in OUT_DIR/table.tsv). The zero-shot values are
# evaluations of the sources' checkpoints, kept in OUT_DIR/zero_shot.tsv (source, agent, source's final return,
# value) so that a rerun does not repeat them.
# --table trains and evaluates nothing: it prints the table from finished runs or their records, e.g.
#   scripts/experiments/generalisation.sh --table results/evidence results/generalisation
# and fails naming the first run or zero-shot value it lacks.
set -euo pipefail
cd "$(dirname "$0")/../.."
table_only=false
if [ "${1:-}" = --table ]; then
    table_only=true
    shift
fi
evidence=${1:-runs/evidence}
out=${2:-runs/generalisation}
ft_steps=${FT_STEPS:-100000}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
if ! $table_only; then
    [ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
    mkdir -p "$out"
fi

sources=()
for kind in coordigraph nervenet mlp; do
    for dir in "$evidence"/centipede_four-"$kind"-s*/; do
        [ -f "$dir/summary.json" ] && sources+=("${dir%/}")
    done
done
if [ ${#sources[@]} -eq 0 ]; then
    echo "generalisation.sh: no finished CentipedeFour runs in $evidence (centipede_four-{coordigraph,nervenet,mlp}-s*);" \
        "train them first with scripts/experiments/graph_evidence.sh $evidence" >&2
    exit 1
fi

if ! $table_only; then
    # shellcheck source=scripts/experiments/lib.sh
    source scripts/experiments/lib.sh
    # One fine-tune or scratch run: source, target env, mode (tuned|scratch).
    run_one() {
        local source=$1 env=$2 mode=$3
        local init=()
        [ "$mode" = tuned ] && init=(--set "run.init_from=$source")
        # The source's own config (same architecture and PPO settings) on the target agent.
        train_run "$out/$(basename "$source")-to-$env-$mode" --config "$source/config.json" --set "env.name=$env" \
            --set "ppo.total_steps=$ft_steps" "${init[@]}" > /dev/null
    }
    export -f run_one train_run
    export out ft_steps bin ARCHIVE
    modes() { # source → the runs it needs: the MLP cannot be fine-tuned across agents
        case $1 in *-mlp-s*) echo scratch ;; *) echo tuned scratch ;; esac
    }
    for source in "${sources[@]}"; do
        for env in centipede_six centipede_ten; do
            for mode in $(modes "$source"); do echo "$source $env $mode"; done
        done
    done | xargs -P "${JOBS:-2}" -L 1 bash -c 'run_one $0 $1 $2'
fi

final() { # run dir → its final average reward, as summary.json has it
    if [ ! -f "$1/summary.json" ]; then
        echo "generalisation.sh: $1 has no summary.json (not finished$($table_only && echo '; --table trains nothing'))" >&2
        return 1
    fi
    sed -n 's/.*"final_return_mean": *\([-0-9.e+]*\).*/\1/p' "$1/summary.json" | head -1
}
zero_shots="$out/zero_shot.tsv"
zero_shot() { # source, env → mean return of 10 deterministic episodes, from zero_shot.tsv or evaluated into it
    local name source_final value=
    name=$(basename "$1")
    source_final=$(final "$1") || return 1
    if [ -f "$zero_shots" ]; then
        value=$(awk -F'\t' -v n="$name" -v e="$2" -v f="$source_final" \
            '$1 == n && $2 == e && $3 == f { v = $4 } END { print v }' "$zero_shots")
    fi
    if [ -z "$value" ]; then
        if $table_only; then
            echo "generalisation.sh: no zero-shot value for $name on $2 (final return $source_final) in $zero_shots;" \
                "--table evaluates nothing" >&2
            return 1
        fi
        value=$("$bin" eval --run "$1" --env "$2" --episodes 10 --deterministic | tail -1 |
            sed -n 's/.*: return \([-0-9.]*\) .*/\1/p')
        [ -n "$value" ] || { echo "generalisation.sh: eval of $1 on $2 printed no return" >&2; return 1; }
        printf '%s\t%s\t%s\t%s\n' "$name" "$2" "$source_final" "$value" >> "$zero_shots"
    fi
    echo "$value"
}
if $table_only; then
    tsv=$(mktemp)
    trap 'rm -f "$tsv"' EXIT
else
    tsv="$out/table.tsv"
fi
# One tab-separated line per source: model, seed, then the seven columns' unrounded values ("—" where none).
for source in "${sources[@]}"; do
    name=$(basename "$source")
    kind=${name#centipede_four-}
    kind=${kind%-s*}
    row="$kind	${name##*-s}	$(final "$source")"
    if [ "$kind" = mlp ]; then
        row="$row	—	—	—	—"
    else
        for env in centipede_six centipede_ten; do row="$row	$(zero_shot "$source" "$env")"; done
        for env in centipede_six centipede_ten; do row="$row	$(final "$out/$name-to-$env-tuned")"; done
    fi
    for env in centipede_six centipede_ten; do row="$row	$(final "$out/$name-to-$env-scratch")"; done
    echo "$row"
done > "$tsv"
echo "| model | seed | CentipedeFour (trained) | zero-shot Six | zero-shot Ten | fine-tuned Six | fine-tuned Ten | scratch Six | scratch Ten |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
# Each model's seed rows, then its mean ± (population) std over seeds per column, as `coordigraph table` has it.
awk -F'\t' '
    function flush(   c, i, m, v, line) {
        if (kind == "") return
        line = "| " kind " | mean ± std"
        for (c = 3; c <= 9; c++) {
            if (n[c] == 0) { line = line " | —"; continue }
            m = 0; for (i = 1; i <= n[c]; i++) m += x[c, i] / n[c]
            v = 0; for (i = 1; i <= n[c]; i++) v += (x[c, i] - m) ^ 2 / n[c]
            line = line sprintf(" | %.1f ± %.1f", m, sqrt(v))
        }
        print line " |"
        delete x; delete n
    }
    $1 != kind { flush(); kind = $1 }
    {
        line = "| " $1 " | " $2
        for (c = 3; c <= 9; c++) {
            if ($c == "—") { line = line " | —"; continue }
            line = line sprintf(" | %.1f", $c); x[c, ++n[c]] = $c
        }
        print line " |"
    }
    END { flush() }' "$tsv"
echo
# The budget as the runs have it (under --table, FT_STEPS is not what trained them).
budget=$(sed -n 's/.*"total_steps": *\([0-9]*\).*/\1/p' "$out/$(basename "${sources[0]}")-to-centipede_six-scratch/config.json")
echo "fine-tune and scratch budget: $budget steps; zero-shot: 10 deterministic episodes of the final CentipedeFour policy;" \
    "— : the MLP's input size is fixed by the agent, so it has no zero-shot or fine-tuned policy"
# No file when there are no graph sources (MLP only): nothing was evaluated, nothing to archive.
if [ -n "${ARCHIVE:-}" ] && ! $table_only && [ -f "$zero_shots" ]; then
    mkdir -p "$ARCHIVE"
    cp "$zero_shots" "$ARCHIVE/.zero_shot.tsv.tmp"
    mv "$ARCHIVE/.zero_shot.tsv.tmp" "$ARCHIVE/zero_shot.tsv"
fi
