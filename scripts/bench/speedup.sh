#!/usr/bin/env bash
# This checkout's PPO training rate against an earlier commit's build, measured in one run (issue 23): builds the
# earlier commit in a git worktree under target/speedup/, then for every config runs `coordigraph bench train` with
# both builds in turn, ROUNDS times (alternating which goes first, so a drift of the machine's speed hits both
# alike), and prints every line, each build's median training rate and their ratio.
#
# Usage: scripts/bench/speedup.sh [--base COMMIT] [--rounds N] [--iterations N] CONFIG...
#   CONFIG is a path in the earlier commit's tree (its shipped settings), e.g. configs/coordigraph/hopper.json;
#   both builds train that same file. Defaults: --base 728dc26 (the commit issue 23 started from), --rounds 3,
#   --iterations 2 (timed PPO iterations per run).
set -euo pipefail
cd "$(dirname "$0")/../.."
base=728dc26 rounds=3 iterations=2
configs=()
while [ $# -gt 0 ]; do
    case $1 in
        --base) base=${2:?--base needs a commit}; shift 2 ;;
        --rounds) rounds=${2:?--rounds needs a number}; shift 2 ;;
        --iterations) iterations=${2:?--iterations needs a number}; shift 2 ;;
        -h | --help) sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        -*) echo "speedup.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) configs+=("$1"); shift ;;
    esac
done
for n in "$rounds" "$iterations"; do
    [[ $n =~ ^[1-9][0-9]*$ ]] || { echo "speedup.sh: --rounds and --iterations take a positive integer, got '$n'" >&2; exit 2; }
done
[ ${#configs[@]} -gt 0 ] || { echo "speedup.sh: name at least one config (see --help)" >&2; exit 2; }
commit=$(git rev-parse --verify --quiet "$base^{commit}") || { echo "speedup.sh: '$base' is not a commit of this repository" >&2; exit 2; }
work=target/speedup/$commit
mkdir -p "$work/configs"
for c in "${configs[@]}"; do
    git show "$commit:$c" > "$work/configs/$(echo "$c" | tr / _)" 2>/dev/null \
        || { echo "speedup.sh: $c is not a file of $base" >&2; exit 2; }
done

[ -d "$work/src" ] || git worktree add --detach "$work/src" "$commit" > /dev/null
(cd "$work/src" && CARGO_TARGET_DIR=../target cargo build --release --locked -q)
cargo build --release --locked -q
before=$work/target/release/coordigraph
after=${CARGO_TARGET_DIR:-target}/release/coordigraph
echo "before: the build of $(git rev-parse --short "$commit"); after: the build of $(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo ' with uncommitted changes')"

rate() { # bench train's last line → its training steps/s
    sed -n 's/.* training \([0-9][0-9]*\) steps\/s.*/\1/p'
}
median() { sort -n | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'; }
for c in "${configs[@]}"; do
    file=$work/configs/$(echo "$c" | tr / _)
    echo "== $c (as of $base), $rounds rounds of $iterations iterations"
    : > "$work/before.rates"
    : > "$work/after.rates"
    for r in $(seq "$rounds"); do
        order="before after"
        [ $((r % 2)) -eq 0 ] && order="after before"
        for which in $order; do
            bin=$before
            [ "$which" = after ] && bin=$after
            line=$("$bin" bench train --config "$file" --iterations "$iterations" 2>&1 | tail -1)
            echo "$which: $line"
            echo "$line" | rate >> "$work/$which.rates"
        done
    done
    b=$(median < "$work/before.rates")
    a=$(median < "$work/after.rates")
    awk -v c="$c" -v b="$b" -v a="$a" 'BEGIN { printf "%s: median training steps/s before %s, after %s: after / before = %.2f\n", c, b, a, a / b }'
done
