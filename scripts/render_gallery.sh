#!/usr/bin/env bash
# Renders trained runs to small GIFs for the docs, training nothing: the first deterministic evaluation episode of
# each run (the episode `coordigraph eval --run DIR --deterministic --episodes 1` scores), 240×180, its first
# DURATION seconds (default 4) in real time at FPS frames a second (default 20), with the default camera
# following the torso, drawn `--plain` (no reflections, skybox or anti-aliasing) with COLORS colours a frame
# (default 16): 300–400 KB each. Each GIF is docs/gallery/<run directory
# name>.gif; its return goes into docs/gallery/returns.txt ("<name>.gif <return>", one line per GIF).
# Usage: scripts/render_gallery.sh RUN_DIR...   (OUT=DIR writes elsewhere; WIDTH, HEIGHT, DURATION, FPS change
# the size, the length and the frame rate; ENV=NAME renders each run zero-shot on another agent, as `eval --env`).
# Needs libosmesa6 (scripts/install-deps.sh); COORDIGRAPH_BIN picks the binary (default: a release build).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -eq 0 ]; then
    echo "usage: scripts/render_gallery.sh RUN_DIR..." >&2
    exit 2
fi
out=${OUT:-docs/gallery}
bin=${COORDIGRAPH_BIN:-${CARGO_TARGET_DIR:-target}/release/coordigraph}
[ -n "${COORDIGRAPH_BIN:-}" ] || cargo build --release --locked -q
mkdir -p "$out"
touch "$out/returns.txt"
for run in "$@"; do
    name=$(basename "${run%/}")${ENV:+-on-$ENV}
    gif="$out/$name.gif"
    env_args=()
    [ -n "${ENV:-}" ] && env_args=(--env "$ENV")
    log=$("$bin" render --run "$run" "${env_args[@]}" --episodes 1 --width "${WIDTH:-240}" \
        --height "${HEIGHT:-180}" --seconds "${DURATION:-4}" --fps "${FPS:-20}" --plain --colors "${COLORS:-16}" --out "$gif")
    ret=$(printf '%s\n' "$log" | awk '$1 == "episode" { print $4; exit }')
    { grep -v "^$name.gif " "$out/returns.txt" || true; echo "$name.gif $ret"; } | sort > "$out/returns.txt.new"
    mv "$out/returns.txt.new" "$out/returns.txt"
    echo "$gif: return $ret, $(du -k "$gif" | cut -f1) KB"
done
