#!/usr/bin/env bash
# The simulated lab bench as a process of its own (`tlroa bench`): streams a
# fault scenario's measurements in real time to the monitor (Zenoh to
# tcp/127.0.0.1:7447 and ROS 2 DDS on 127.0.0.1 by default) and prints the
# true outcome.
#
#   launch-scripts/bench.sh [--scenario FILE.toml] [tlroa bench ARGS...]
#
# Default scenario: launch-scripts/scenarios/paper-fault-averaged.toml (the
# paper's fault on the averaged converter model). Builds tlroa first if needed.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/lib/tlroa.sh"
tlroa_build
scenario=()
[[ " $* " == *" --scenario "* || " $* " == *" --scenario="* ]] || scenario=(--scenario "$tlroa_repo/launch-scripts/scenarios/paper-fault-averaged.toml")
exec "$TLROA" bench "${scenario[@]}" "$@"
