# Sourced by the launch scripts (demo.sh, monitor.sh, bench.sh, lab.sh, soak.sh, farm-load.sh):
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

# tlroa_positive_numbers FLAGS VALUE...: each VALUE a positive decimal
# number, else one line naming FLAGS (the script's options they came from)
# and exit 2.
tlroa_positive_numbers() {
  local flags="$1" v
  shift
  for v in "$@"; do
    [[ "$v" =~ ^[0-9]+(\.[0-9]+)?$ ]] && awk -v x="$v" 'BEGIN { exit !(x > 0) }' || {
      echo "$(basename "$0"): $flags are positive numbers, not $v" >&2
      exit 2
    }
  done
}

# Running (a child that ended stays a zombie until waited for).
tlroa_alive() { [[ -r /proc/$1/stat ]] && [[ "$(cut -d')' -f2 "/proc/$1/stat" 2>/dev/null)" != " Z"* ]]; }

# tlroa_wait_for WHAT PID SECONDS CMD...: until CMD succeeds; fails with a
# line naming WHAT if process PID ends first or SECONDS pass.
tlroa_wait_for() {
  local what="$1" pid="$2" seconds="$3"
  shift 3
  local deadline=$((SECONDS + seconds))
  until "$@"; do
    if ! tlroa_alive "$pid"; then
      echo "$(basename "$0"): the $what ended before it was ready" >&2
      return 1
    fi
    if ((SECONDS >= deadline)); then
      echo "$(basename "$0"): the $what was not ready after $seconds s" >&2
      return 1
    fi
    sleep 0.2
  done
}

# tlroa_wait_drained LOG FROM [SECONDS]: until the monitor logging to LOG
# has worked off what it received after line FROM (its feed ended): the
# last STALE / "data resumed" line after FROM is STALE and no such line
# follows for 1 s (in a farm each converter goes stale as its own queue
# runs dry). On a busy machine the monitor runs seconds behind the stream,
# so a fixed wait loses the end of it. Fails after SECONDS (default 60).
tlroa_wait_drained() {
  local log="$1" from="$2" quiet=0 seen="" lines deadline=$((SECONDS + ${3:-60}))
  while ((quiet < 5)); do
    ((SECONDS < deadline)) || return 1
    lines="$(tail -n +"$((from + 1))" "$log" | grep -E ": (STALE|data resumed)")"
    if [[ "$lines" == "$seen" && "$(tail -n 1 <<<"$lines")" == *STALE* ]]; then
      quiet=$((quiet + 1))
    else
      quiet=0
      seen="$lines"
    fi
    sleep 0.2
  done
}

# tlroa_run_dir PREFIX: the run's directory, $out if set (kept), else a
# temporary one removed at exit; at exit the processes $bench_pid and
# $monitor_pid, where set, are stopped first (soak.sh, farm-load.sh).
tlroa_run_dir() {
  keep=1
  if [[ -z "${out:-}" ]]; then
    out="$(mktemp -d -t "$1.XXXXXX")"
    keep=0
  fi
  mkdir -p "$out"
  monitor_pid="" bench_pid=""
  trap tlroa_run_dir_cleanup EXIT
}
tlroa_run_dir_cleanup() {
  local p
  for p in $bench_pid $monitor_pid; do kill -TERM "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  ((keep)) || rm -rf "$out"
}
