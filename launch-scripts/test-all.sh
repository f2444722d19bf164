#!/usr/bin/env bash
# The whole test suite: what `.ci/run` calls and the README's test command.
#
# 1. Installs what the tests need, idempotently: the Python peers' venv
#    (real cyclonedds, eclipse-zenoh, rclpy, rerun-sdk) and the Debian tools
#    for network namespaces (launch-scripts/setup-python.sh); builds msgs/
#    with colcon against the ROS 2 Jazzy wheels (launch-scripts/build-msgs.sh);
#    installs the Zenoh router zenohd 1.10.2 into ~/.cache/tlroa/zenohd
#    (launch-scripts/setup-zenohd.sh: compiled once, reused after).
# 2. Fetches the crates (the only step that needs the registry).
# 3. Runs every test inside a private network namespace that has only `lo`
#    (launch-scripts/netns-run.sh), so DDS discovery and Zenoh stay on this
#    machine whatever the tests do.
#
# The cargo target directory and the venv live outside the clone, so a fresh
# clone on the same machine reuses the build; on a new machine they are made.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/tlroa/target}"
export TLROA_VENV="${TLROA_VENV:-$HOME/.cache/tlroa/venv}"
mkdir -p "$(dirname "$CARGO_TARGET_DIR")"

echo "== setting up the Python peers ($TLROA_VENV)"
launch-scripts/setup-python.sh >/dev/null
echo "== building msgs/ (tlroa_msgs) with colcon"
launch-scripts/build-msgs.sh >/dev/null
echo "== installing the Zenoh router (zenohd 1.10.2, cached outside the clone)"
TLROA_ZENOHD="$(launch-scripts/setup-zenohd.sh | tail -n 1)"
export TLROA_ZENOHD
echo "== fetching crates"
cargo fetch --locked >/dev/null
echo "== building"
cargo build --locked --offline --all-targets
echo "== running the tests in a private network namespace (only lo)"
exec launch-scripts/netns-run.sh cargo test --locked --offline --all-targets "$@"
