#!/usr/bin/env bash
# The monitor node as a process of its own (`tlroa monitor`), with the
# binary's defaults: Zenoh listening on tcp/127.0.0.1:7447 and ROS 2 DDS on
# 127.0.0.1, the paper-eq19 parameters, until SIGINT/SIGTERM; then the report.
#
#   launch-scripts/monitor.sh [tlroa monitor ARGS...]
#
# e.g. --preset paper-table1, --config FILE.toml, --no-dds,
# --rerun-connect rerun+http://127.0.0.1:9876/proxy (viewer.sh),
# --rerun-save FILE.rrd. Builds tlroa first if needed (lib/tlroa.sh).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib/tlroa.sh"
tlroa_build
exec "$TLROA" monitor "$@"
