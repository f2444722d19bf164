#!/usr/bin/env bash
# The main job on an embedded default: the monitor node and a simulated lab
# bench (averaged converter model, the paper's fault) talking over Zenoh on
# loopback; no external server. Same target directory and profile as the
# test command, so nothing is compiled twice. Extra arguments go to
# `tlroa demo` (e.g. --clearing-ms 420, --rerun-save demo.rrd).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/tlroa/target}"
exec cargo run --locked --quiet -- demo "$@"
