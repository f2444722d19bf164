#!/usr/bin/env bash
# Runs a command in a private network namespace that has only `lo`, so that
# DDS discovery (multicast) and everything else stays on this machine.
#
#   launch-scripts/netns-run.sh CMD [ARGS...]
#
# Inside: lo is up and multicast-capable with a 224.0.0.0/4 route on it
# (DDS SPDP uses 239.255.0.1), and TLROA_NETNS=1 is set so a test that
# re-execs itself here knows it is inside. Needs root (or CAP_SYS_ADMIN):
# `unshare -n`. Already inside (TLROA_NETNS=1): just runs CMD.
set -euo pipefail
if [[ $# -eq 0 ]]; then
  echo "usage: $0 CMD [ARGS...]" >&2
  exit 2
fi
if [[ "${TLROA_NETNS:-}" == 1 ]]; then
  exec "$@"
fi
exec unshare --net -- bash -c '
  set -e
  ip link set lo up
  ip link set lo multicast on
  ip route add 224.0.0.0/4 dev lo 2>/dev/null || true
  export TLROA_NETNS=1
  exec "$@"
' netns-run "$@"
