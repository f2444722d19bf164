#!/usr/bin/env bash
# The main job on an embedded default: the monitor node and a simulated lab
# bench (averaged converter model, the paper's fault) talking over Zenoh on
# loopback; no external server. Builds tlroa first if needed (the first run
# says so and shows cargo's progress: several minutes), with the same target
# directory and profile as launch-scripts/test-all.sh, so nothing is
# compiled twice. Extra arguments go to `tlroa demo` (e.g. --clearing-ms 420,
# --no-rerun-save). The recording goes to demo.rrd in the current directory
# and the last line says how to open it.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib/tlroa.sh"
tlroa_build
exec "$TLROA" demo "$@"
