#!/usr/bin/env bash
# Soak: one converter's 10 kHz stream through the monitor node for a long
# time, with the default transports (Zenoh and ROS 2 DDS, every sample twice),
# the node's resident memory (RSS) sampled once a second, and its growth
# reported. Runs in a private network namespace (launch-scripts/netns-run.sh:
# DDS discovery stays on this machine).
#
#   launch-scripts/soak.sh [--duration-s S] [--rate-hz HZ] [--fault-every-s S]
#                          [--out DIR] [-- tlroa monitor ARGS...]
#
#   --duration-s S     how long the bench streams (default 600: 10 minutes)
#   --rate-hz HZ       its sample rate (default 10000)
#   --fault-every-s S  a fault (paper-table1's, cleared after 0.25 s) every
#                      S seconds (default 5), so the fault path is soaked too
#   --out DIR          keep the scenario, the RSS samples (rss.csv: seconds,
#                      kB), the monitor's log and report there (default: a
#                      temporary directory, removed at the end)
#
# Memory is measured after a warm-up (a fifth of the run, at least 10 s and
# at most 60 s: the allocator's pools, the history buffers, the first fault):
# the report gives the RSS at the end of the warm-up, at the end, the largest,
# the growth from the first to the last and the least-squares slope over the
# whole time after the warm-up [kB/min]. The last line of stdout is the
# summary as one JSON object (tests/live.rs runs a 60 s version and reads it).
#
# The CI version (`cargo test --test live soak_60s`) runs this with
# --duration-s 60; the README's figures come from the full 10 minutes.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

duration_s=600
rate_hz=10000
fault_every_s=5
out=""
monitor_args=()
while (($#)); do
  case "$1" in
    --duration-s) duration_s="$2"; shift 2 ;;
    --rate-hz) rate_hz="$2"; shift 2 ;;
    --fault-every-s) fault_every_s="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --) shift; monitor_args=("$@"); break ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "soak.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
source "$here/lib/tlroa.sh"
tlroa_positive_numbers "--duration-s, --rate-hz and --fault-every-s" "$duration_s" "$rate_hz" "$fault_every_s"

# DDS stays inside a namespace of our own (re-exec there once, with the
# binary found or built outside, where the registry is reachable).
if [[ "${TLROA_NETNS:-}" != 1 ]]; then
  tlroa_build
  export TLROA_BIN="$TLROA"
  exec "$here/netns-run.sh" "${BASH_SOURCE[0]}" --duration-s "$duration_s" --rate-hz "$rate_hz" \
    --fault-every-s "$fault_every_s" ${out:+--out "$out"} -- "${monitor_args[@]}"
fi
tlroa_build

tlroa_run_dir tlroa-soak

# The bench's scenario: paper-table1 on the reduced-order plant, a fault
# every --fault-every-s seconds from 2 s on.
scenario="$out/soak.toml"
{
  echo "# launch-scripts/soak.sh: ${duration_s} s at ${rate_hz} Hz, a fault every ${fault_every_s} s"
  echo "converter_id = \"wt-soak\""
  echo "duration_s = $duration_s"
  echo "output_rate_hz = $rate_hz"
  echo "[system]"
  echo "preset = \"paper-table1\""
  awk -v d="$duration_s" -v e="$fault_every_s" 'BEGIN {
    for (t = 2; t + 0.25 + 1 < d; t += e)
      printf "[[fault]]\ninception_s = %.3f\nclearing_s = %.3f\n", t, t + 0.25
  }'
  echo "[plant]"
  echo "kind = \"reduced-order\""
} >"$scenario"
faults="$(grep -c '^\[\[fault\]\]' "$scenario")"

# The node, with its own table cache (computed once, here).
export XDG_CACHE_HOME="$out/cache"
"$TLROA" monitor --preset paper-table1 --json "${monitor_args[@]}" \
  >"$out/report.json" 2>"$out/monitor.log" &
monitor_pid=$!
table_ready() { grep -q "TLRoA table ready\|TLRoA table loaded" "$out/monitor.log" 2>/dev/null; }
tlroa_wait_for "monitor's table" "$monitor_pid" 120 table_ready || { cat "$out/monitor.log" >&2; exit 1; }

echo "soak: ${duration_s} s at ${rate_hz} Hz, ${faults} faults, both transports; RSS of the monitor (pid $monitor_pid) every second into $out/rss.csv" >&2
"$TLROA" bench --scenario "$scenario" >"$out/bench.log" 2>&1 &
bench_pid=$!
rss_kb() { awk '/^VmRSS:/ { print $2 }' "/proc/$1/status" 2>/dev/null; }
start=$SECONDS
: >"$out/rss.csv"
while kill -0 "$bench_pid" 2>/dev/null; do
  r="$(rss_kb "$monitor_pid")"
  [[ -n "$r" ]] || { echo "soak.sh: the monitor died" >&2; exit 1; }
  echo "$((SECONDS - start)) $r" >>"$out/rss.csv"
  sleep 1
done
bench_status=0
wait "$bench_pid" || bench_status=$?
bench_pid=""
sleep 0.5
kill -TERM "$monitor_pid"
monitor_status=0
wait "$monitor_pid" || monitor_status=$?
monitor_pid=""
if ((bench_status != 0 || monitor_status != 0)); then
  cat "$out/bench.log" "$out/monitor.log" >&2
  echo "soak.sh: bench exit $bench_status, monitor exit $monitor_status" >&2
  exit 1
fi

# The summary: RSS after the warm-up, at the end, the largest, growth and
# slope; the monitor's counts.
warmup_s="$(awk -v d="$duration_s" 'BEGIN { w = d / 5; if (w < 10) w = 10; if (w > 60) w = 60; print int(w) }')"
report="$(grep '^{' "$out/report.json" | tail -n 1)"
summary="$(awk -v w="$warmup_s" -v d="$duration_s" -v r="$rate_hz" -v f="$faults" -v report="$report" '
  $1 >= w { n++; x = $1; y = $2; sx += x; sy += y; sxx += x * x; sxy += x * y
            if (n == 1) first = y; last = y; if (y > max) max = y }
  END {
    if (n < 2) { print "{}"; exit 1 }
    slope = (n * sxy - sx * sy) / (n * sxx - sx * sx) * 60
    printf "{\"soak\":{\"duration_s\":%s,\"rate_hz\":%s,\"faults\":%d,\"warmup_s\":%d,\"samples\":%d,", d, r, f, w, n
    printf "\"rss_after_warmup_kb\":%d,\"rss_end_kb\":%d,\"rss_max_kb\":%d,\"growth_kb\":%d,\"slope_kb_per_min\":%.1f},", first, last, max, last - first, slope
    printf "\"report\":%s}\n", (report == "" ? "null" : report)
  }' "$out/rss.csv")"
echo "soak: RSS $(awk -v s="$summary" 'BEGIN {
  match(s, /"rss_after_warmup_kb":[0-9]+/); a = substr(s, RSTART + 22, RLENGTH - 22)
  match(s, /"rss_end_kb":[0-9]+/); b = substr(s, RSTART + 13, RLENGTH - 13)
  match(s, /"slope_kb_per_min":[-0-9.]+/); c = substr(s, RSTART + 19, RLENGTH - 19)
  printf "%.1f MB after the %d s warm-up, %.1f MB at the end (%+.1f MB), slope %s kB/min", a / 1024, '"$warmup_s"', b / 1024, (b - a) / 1024, c
}')" >&2
echo "$summary"
