#!/usr/bin/env bash
# The lab on one machine, as three processes talking over loopback: the Rerun
# viewer (viewer.sh), the monitor node (monitor.sh) streaming its recording to
# the viewer, and the simulated bench (bench.sh) streaming a fault scenario to
# the monitor in real time. For users without ROS 2 (with it:
# tlroa.launch.py). Ends when the bench is done and the monitor has worked
# off what it received: the monitor is stopped (its report is printed) and
# the viewer stays open until you close it;
# Ctrl-C stops everything it started.
#
#   launch-scripts/lab.sh [OPTIONS] [-- tlroa monitor ARGS...]
#
#   --scenario FILE.toml       bench scenario (default scenarios/paper-fault-averaged.toml)
#   --transport zenoh|dds|both measurements over Zenoh (default), ROS 2 DDS, or both
#   --zenoh-port N             the monitor's Zenoh port on 127.0.0.1 (default 7447)
#   --viewer-port N            the viewer's port on 127.0.0.1 (default 9876)
#   --no-viewer                no viewer (the monitor still saves its recording)
#   --viewer-save FILE.rrd     a viewer without a window that writes what it
#                              receives to FILE.rrd (headless machines, tests)
#   --save FILE.rrd            the monitor's own recording (default lab.rrd;
#                              --save '' for none)
#
# The monitor's parameters must describe the bench's converter: the default
# scenario is paper-eq19, the monitor's default; for another one pass e.g.
# `-- --preset paper-table1`.
set -euo pipefail
# Job control: each process below in a process group of its own, which is
# stopped as a whole (the viewer is a wrapper around the viewer binary), and
# which gets SIGINT (background jobs of a script without it ignore SIGINT).
set -m
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/lib/tlroa.sh"

scenario="$here/scenarios/paper-fault-averaged.toml"
transport=zenoh
zenoh_port=7447
viewer_port=9876
viewer=window
viewer_save=""
save=lab.rrd
monitor_args=()
while (($#)); do
  case "$1" in
    --scenario) scenario="$2"; shift 2 ;;
    --transport) transport="$2"; shift 2 ;;
    --zenoh-port) zenoh_port="$2"; shift 2 ;;
    --viewer-port) viewer_port="$2"; shift 2 ;;
    --no-viewer) viewer=none; shift ;;
    --viewer-save) viewer=headless; viewer_save="$2"; shift 2 ;;
    --save) save="$2"; shift 2 ;;
    --) shift; monitor_args=("$@"); break ;;
    -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "lab.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$transport" in
  zenoh) monitor_tx=(--no-dds); bench_tx=(--no-dds) ;;
  dds) monitor_tx=(--no-zenoh); bench_tx=(--no-zenoh) ;;
  both) monitor_tx=(); bench_tx=() ;;
  *) echo "lab.sh: --transport is zenoh, dds or both, not $transport" >&2; exit 2 ;;
esac
if [[ "$transport" != dds ]]; then
  monitor_tx+=(--zenoh-listen "tcp/127.0.0.1:$zenoh_port")
  bench_tx+=(--zenoh-connect "tcp/127.0.0.1:$zenoh_port")
fi

tlroa_build
export TLROA_BIN="$TLROA" # the three scripts below build nothing more

viewer_pid="" monitor_pid=""
log="$(mktemp -t tlroa-lab-monitor.XXXXXX)"
# Stop the process group of `pid`: SIGINT (a clean stop: reports, files
# flushed), SIGTERM after 15 s.
stop() {
  local pid="$1" i
  kill -INT -- "-$pid" 2>/dev/null || return 0
  for ((i = 0; i < 150; i++)); do
    tlroa_alive "$pid" || break
    sleep 0.1
  done
  kill -TERM -- "-$pid" 2>/dev/null || true
}
cleanup() {
  local pid
  for pid in $monitor_pid $viewer_pid; do
    stop "$pid"
  done
  wait 2>/dev/null || true
  rm -f "$log"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

listening() { (: </dev/tcp/127.0.0.1/"$1") 2>/dev/null; }
table_ready() { grep -q "TLRoA table \(ready\|loaded\)" "$log"; }

rerun_sink=()
if [[ "$viewer" != none ]]; then
  viewer_args=(--port "$viewer_port")
  [[ "$viewer" == headless ]] && viewer_args+=(--save "$viewer_save")
  "$here/viewer.sh" "${viewer_args[@]}" &
  viewer_pid=$!
  tlroa_wait_for viewer "$viewer_pid" 60 listening "$viewer_port"
  rerun_sink=(--rerun-connect "rerun+http://127.0.0.1:$viewer_port/proxy")
fi
[[ -n "$save" ]] && rerun_sink+=(--rerun-save "$save")

echo "lab.sh: starting the monitor (${monitor_tx[*]} ${monitor_args[*]})" >&2
"$here/monitor.sh" "${monitor_tx[@]}" "${rerun_sink[@]}" "${monitor_args[@]}" \
  2> >(tee -a "$log" >&2) &
monitor_pid=$!
tlroa_wait_for monitor "$monitor_pid" 300 table_ready

echo "lab.sh: starting the bench ($scenario)" >&2
before=$(wc -l <"$log")
"$here/bench.sh" --scenario "$scenario" "${bench_tx[@]}" --start-delay-s 1
# What the monitor received is worked off before it is stopped: on a busy
# machine it runs seconds behind the stream (a fixed 2 s wait lost 37 % of
# it once). Worked off = the converter went stale after the bench ended
# (silence, or its feed's token gone) and did not resume for 1 s; at most
# 60 s.
tlroa_wait_drained "$log" "$before" 60 ||
  echo "lab.sh: the monitor still had data to work off after 60 s; stopping it" >&2
stop "$monitor_pid"
status=0
wait "$monitor_pid" || status=$?
monitor_pid=""
if ((status != 0)); then
  echo "lab.sh: the monitor exited with $status" >&2
  exit "$status"
fi
[[ -n "$save" ]] && echo "lab.sh: the monitor's recording: $save (open it with launch-scripts/viewer.sh $save)" >&2
case "$viewer" in
  window)
    echo "lab.sh: the viewer stays open; close its window (or Ctrl-C) to end" >&2
    wait "$viewer_pid" || true
    ;;
  headless)
    # Let it write what it has, then stop it.
    sleep 1
    stop "$viewer_pid"
    wait "$viewer_pid" || true
    echo "lab.sh: what the viewer received: $viewer_save" >&2
    ;;
esac
viewer_pid=""
