#!/usr/bin/env bash
# Farm load: N converters of ten parameter sets (tests/common/farm_sets.rs),
# each at --rate-hz, one grid fault hitting all of them, from one bench
# process through ONE farm monitor node (`tlroa monitor --farm`). Reports
# what a farm operator sizes a monitor host by: the time until every table
# is ready (computed once per distinct set), the node's peak resident
# memory, the share of measurements accepted, and the margins' residence
# (receive → handed to the transports) p50/p99. Runs in a private network
# namespace (launch-scripts/netns-run.sh), both transports unless --no-dds.
#
#   launch-scripts/farm-load.sh [--converters N] [--rate-hz HZ]
#                               [--duration-s S] [--no-dds] [--out DIR]
#
#   --converters N   how many converters (default 100; a multiple of 10)
#   --rate-hz HZ     each one's sample rate (default 1000)
#   --duration-s S   how long the bench streams (default 3.5: past every
#                    TLRoA horizon of the fault at 0.5 s, cleared 0.77 s)
#   --no-dds         Zenoh only, on both sides
#   --out DIR        keep the scenario, farm file, logs and report there
#
# Use a release binary for the figures (TLROA_BIN=target/release/tlroa):
# a debug build's Zenoh is several times slower. The last line of stdout is
# one JSON object (tests/live.rs runs a short version and reads it).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

converters=100
rate_hz=1000
duration_s=3.5
no_dds=0
out=""
while (($#)); do
  case "$1" in
    --converters) converters="$2"; shift 2 ;;
    --rate-hz) rate_hz="$2"; shift 2 ;;
    --duration-s) duration_s="$2"; shift 2 ;;
    --no-dds) no_dds=1; shift ;;
    --out) out="$2"; shift 2 ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "farm-load.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
[[ "$converters" =~ ^[1-9][0-9]*0$ ]] || {
  echo "farm-load.sh: --converters is a positive multiple of 10, not $converters" >&2
  exit 2
}
source "$here/lib/tlroa.sh"
tlroa_positive_numbers "--rate-hz and --duration-s" "$rate_hz" "$duration_s"

if [[ "${TLROA_NETNS:-}" != 1 ]]; then
  tlroa_build
  export TLROA_BIN="$TLROA"
  args=(--converters "$converters" --rate-hz "$rate_hz" --duration-s "$duration_s")
  ((no_dds)) && args+=(--no-dds)
  [[ -n "$out" ]] && args+=(--out "$out")
  exec "$here/netns-run.sh" "${BASH_SOURCE[0]}" "${args[@]}"
fi
tlroa_build

tlroa_run_dir tlroa-farm-load

# The ten sets, as the tests have them (SCR, k_p, k_i on paper-eq19).
mapfile -t sets < <(grep -o '^    ([0-9., ]*),' "$here/../tests/common/farm_sets.rs" | tr -d '() ' | sed 's/,$//')
((${#sets[@]} == 10)) || { echo "farm-load.sh: expected 10 sets in tests/common/farm_sets.rs" >&2; exit 1; }
per_set=$((converters / 10))
scenario="$out/farm.toml" farm="$out/farm-monitor.toml"
{
  echo "# launch-scripts/farm-load.sh: $converters converters at $rate_hz Hz for $duration_s s"
  echo "duration_s = $duration_s"
  echo "output_rate_hz = $rate_hz"
  printf '[system]\npreset = "paper-eq19"\n[plant]\nkind = "reduced-order"\n'
  printf '[[fault]]\ninception_s = 0.5\nclearing_s = 0.77\nramp_ka_per_s = 28.4\n'
} >"$scenario"
printf 'unmatched = "reject"\n[defaults]\npreset = "paper-eq19"\n' >"$farm"
for k in "${!sets[@]}"; do
  IFS=, read -r scr kp ki <<<"${sets[$k]}"
  fields="scr = $scr"$'\n'"kp = $kp"$'\n'"ki = $ki"
  printf '[[converter]]\nid = "wt-%d"\ncount = %d\n[converter.system]\n%s\n' "$k" "$per_set" "$fields" >>"$scenario"
  printf '[[converter]]\nid = "wt-%d-*"\n%s\n' "$k" "$fields" >>"$farm"
done

transport=() # the same on both sides
((no_dds)) && transport=(--no-dds)

# The node, with its own table cache (every table computed here, timed).
export XDG_CACHE_HOME="$out/cache"
"$TLROA" monitor --farm "$farm" --json "${transport[@]}" \
  >"$out/report.json" 2>"$out/monitor.log" &
monitor_pid=$!
all_ready() { grep -q "TLRoA table ready (10 of 10)" "$out/monitor.log" 2>/dev/null; }
tlroa_wait_for "monitor's tables" "$monitor_pid" 300 all_ready || { cat "$out/monitor.log" >&2; exit 1; }
echo "farm-load: $converters converters × $rate_hz Hz for $duration_s s through one monitor (pid $monitor_pid)" >&2
before=$(wc -l <"$out/monitor.log")
"$TLROA" bench --scenario "$scenario" "${transport[@]}" >"$out/bench.log" 2>&1 &
bench_pid=$!
bench_status=0
wait "$bench_pid" || bench_status=$?
bench_pid=""
tlroa_wait_drained "$out/monitor.log" "$before" 60 ||
  echo "farm-load.sh: the monitor still had data to work off after 60 s; stopping it" >&2
hwm_kb="$(awk '/^VmHWM:/ { print $2 }' "/proc/$monitor_pid/status" 2>/dev/null || echo 0)"
kill -TERM "$monitor_pid"
monitor_status=0
wait "$monitor_pid" || monitor_status=$?
monitor_pid=""
if ((bench_status != 0 || monitor_status != 0)); then
  cat "$out/bench.log" "$out/monitor.log" >&2
  echo "farm-load.sh: bench exit $bench_status, monitor exit $monitor_status" >&2
  exit 1
fi
report="$(grep '^{' "$out/report.json" | tail -n 1)"
sent="$(grep -o 'farm of [0-9]* converters: [0-9]* samples' "$out/bench.log" | awk '{ print $5 }')"
echo "farm-load: $(grep -o 'farm of .*' "$out/bench.log" | head -n 1); monitor peak RSS $((hwm_kb / 1024)) MB" >&2
printf '{"farm_load":{"converters":%d,"rate_hz":%s,"duration_s":%s,"dds":%s,"samples_sent":%s,"rss_peak_kb":%d},"report":%s}\n' \
  "$converters" "$rate_hz" "$duration_s" "$((no_dds ? 0 : 1))" "${sent:-0}" "$hwm_kb" "${report:-null}" \
  | sed 's/"dds":0/"dds":false/; s/"dds":1/"dds":true/'
