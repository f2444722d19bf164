#!/usr/bin/env bash
# Remakes every committed recording (recordings/NAME.rrd from
# recordings/scenarios/NAME.toml) with today's monitor and engine, then
# replays each one to check it agrees with itself.
#
#   launch-scripts/remake-recordings.sh            # all of them
#   launch-scripts/remake-recordings.sh NAME...    # some
#
# Run it after any change to what the monitor or the TLRoA engine computes:
# `tests/replay.rs` fails while a recording differs from what today's code
# makes of its measurements. Then review `git diff --stat recordings/` and
# the verdicts printed here (tests/replay.rs checks them too) and commit.
#
# Same cargo target directory and profile as the tests and the demo.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/tlroa/target}"

# --all-targets: the features the tests build with, so nothing is compiled twice.
cargo build --locked --all-targets
tlroa="$CARGO_TARGET_DIR/debug/tlroa"

if [[ $# -gt 0 ]]; then
  names=("$@")
else
  names=()
  for f in recordings/scenarios/*.toml; do
    names+=("$(basename "$f" .toml)")
  done
fi

for name in "${names[@]}"; do
  scenario="recordings/scenarios/$name.toml"
  out="recordings/$name.rrd"
  [[ -f "$scenario" ]] || { echo "no scenario $scenario" >&2; exit 2; }
  echo "== $name"
  # Into a temporary file first: a failed run leaves the old recording.
  tmp="$(mktemp --suffix=.rrd)"
  "$tlroa" record --scenario "$scenario" --out "$tmp"
  mv "$tmp" "$out"
  "$tlroa" replay "$out" >/dev/null || {
    echo "$out does not replay to itself" >&2
    exit 1
  }
done
echo "remade: ${names[*]}"
