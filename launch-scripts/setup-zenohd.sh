#!/usr/bin/env bash
# Installs (idempotently) the Zenoh router the deployment and its tests use:
# zenohd 1.10.2, the same Zenoh as the crate's, built from crates.io with
# `cargo install --locked` into a cache outside the clone, and reused from
# there (a fresh clone on the same machine builds nothing).
#
#   TLROA_ZENOHD_ROOT  install root (default: ~/.cache/tlroa/zenohd)
#
# The first install compiles zenohd (measured on 2 cores: see README,
# "Across machines"); its build directory is removed afterwards, only the
# binary is kept. Prints the binary's path on the last line of stdout.
set -euo pipefail
version=1.10.2
root="${TLROA_ZENOHD_ROOT:-$HOME/.cache/tlroa/zenohd}"
bin="$root/bin/zenohd"
if [[ -x "$bin" ]] && "$bin" --version 2>/dev/null | grep -q "v$version\b"; then
  echo "$bin"
  exit 0
fi
mkdir -p "$root"
echo "setup-zenohd: installing zenohd $version into $root (first time only; several minutes)" >&2
start=$(date +%s)
# Below the tests' own build in priority; its own target directory, removed
# once the binary is in place.
nice -n 10 cargo install zenohd --version "$version" --locked --force \
  --root "$root" --target-dir "$root/build" >&2
rm -rf "$root/build"
echo "setup-zenohd: zenohd $version installed in $(( $(date +%s) - start )) s" >&2
"$bin" --version >/dev/null
echo "$bin"
