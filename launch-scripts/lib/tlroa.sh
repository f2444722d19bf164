# Sourced by the launch scripts (demo.sh, monitor.sh, bench.sh, lab.sh):
# finds the `tlroa` binary, building it first when needed.
#
#   TLROA_BIN          use this binary and build nothing
#   CARGO_TARGET_DIR   cargo's target directory (default ~/.cache/tlroa/target,
#                      the one launch-scripts/test-all.sh uses: one build for both)
#
# After `tlroa_build`, $TLROA is the binary. The build shows cargo's own
# progress on stderr; a first build says up front that it takes minutes.

tlroa_repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"

tlroa_build() {
  if [[ -n "${TLROA_BIN:-}" ]]; then
    TLROA="$TLROA_BIN"
    return
  fi
  export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/tlroa/target}"
  TLROA="$CARGO_TARGET_DIR/debug/tlroa"
  if ! command -v cargo >/dev/null; then
    echo "tlroa: cargo is not on PATH: install Rust (https://rustup.rs), or set TLROA_BIN to a built tlroa" >&2
    exit 2
  fi
  if [[ ! -x "$TLROA" ]]; then
    echo "tlroa: first run: building tlroa and its dependencies into $CARGO_TARGET_DIR." >&2
    echo "tlroa: this takes several minutes (about 15 on 2 cores); cargo's progress follows. Later runs start in seconds." >&2
  fi
  cargo build --locked --manifest-path "$tlroa_repo/Cargo.toml" --bin tlroa
}

# The Rerun viewer: $TLROA_RERUN, else `rerun` on PATH, else the one
# launch-scripts/setup-python.sh installs; sets $RERUN or fails with what to do.
tlroa_find_viewer() {
  local venv="${TLROA_VENV:-$HOME/.cache/tlroa/venv}"
  if [[ -n "${TLROA_RERUN:-}" ]]; then
    RERUN="$TLROA_RERUN"
  elif command -v rerun >/dev/null; then
    RERUN="$(command -v rerun)"
  elif [[ -x "$venv/bin/rerun" ]]; then
    RERUN="$venv/bin/rerun"
  else
    local pin
    pin="$(grep -o 'rerun-sdk==[0-9.]*' "$tlroa_repo/launch-scripts/setup-python.sh" | head -n 1)"
    echo "tlroa: no Rerun viewer found: pip install $pin (the version tlroa logs with), or run launch-scripts/setup-python.sh" >&2
    exit 2
  fi
}
