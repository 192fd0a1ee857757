#!/usr/bin/env bash
# Installs what building and testing CoordiGraph-rs needs on Debian 12: MuJoCo 2.2.2 (libmujoco-dev), libclang for
# bindgen, DejaVu Sans for the labels of `coordigraph plot`, Mesa's off-screen OpenGL (libosmesa6, software
# rendering: no display, no GPU) and ffmpeg for `coordigraph render`, and a Rust toolchain if none is on PATH.
# Idempotent: does nothing when everything is present. Only `render` uses libosmesa6 and ffmpeg (the program opens
# OSMesa at run time), so building and training work without them.
set -euo pipefail

packages=(libmujoco-dev libclang-dev pkg-config fonts-dejavu-core libosmesa6 ffmpeg)
missing=()
for package in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "install-deps: installing ${missing[*]}"
    sudo_cmd=""
    [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq "${missing[@]}" >/dev/null
fi

if ! command -v cargo >/dev/null 2>&1; then
    [ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
fi
if ! command -v cargo >/dev/null 2>&1; then
    echo "install-deps: no cargo found; installing Debian's rustc/cargo"
    sudo_cmd=""
    [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq cargo rustc >/dev/null
fi
