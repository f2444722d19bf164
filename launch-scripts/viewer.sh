#!/usr/bin/env bash
# The Rerun viewer as a process of its own, listening for monitors on
# loopback only:
#
#   launch-scripts/viewer.sh [--port N] [--save FILE.rrd] [RERUN ARGS...]
#
# Then stream a monitor to it with
#   launch-scripts/monitor.sh --rerun-connect rerun+http://127.0.0.1:9876/proxy
# (lab.sh does it all). --save FILE.rrd runs it without a window and writes
# what it receives to FILE.rrd (headless machines, tests). The viewer runs
# with Rerun's usage analytics off (its own config in ~/.cache/tlroa/rerun-config;
# TLROA_RERUN_CONFIG=user keeps yours). Finds the viewer as lib/tlroa.sh says.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib/tlroa.sh"
port="${TLROA_VIEWER_PORT:-9876}"
args=()
while (($#)); do
  case "$1" in
    --port) port="$2"; shift 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
tlroa_find_viewer
if [[ "${TLROA_RERUN_CONFIG:-}" != user ]]; then
  export XDG_CONFIG_HOME="$HOME/.cache/tlroa/rerun-config"
  if [[ ! -f "$XDG_CONFIG_HOME/rerun/analytics.json" ]]; then
    "$RERUN" analytics disable >/dev/null 2>&1
  fi
fi
echo "viewer: listening on 127.0.0.1:$port; monitors connect with --rerun-connect rerun+http://127.0.0.1:$port/proxy" >&2
# Its own INFO lines are noise beside ours.
export RUST_LOG="${RUST_LOG:-warn}"
exec "$RERUN" --bind 127.0.0.1 --port "$port" "${args[@]}"
