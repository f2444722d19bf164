#!/usr/bin/env bash
# Remakes the README's pictures in assets/readme/ (after a change to the
# figures, the logger's look or the recordings):
#   answer-paper-eq19.png             tlroa plot --preset paper-eq19 --figure answer
#   viewer-later-window-reentry.png   the Rerun viewer on recordings/later-window-reentry.rrd,
#                                     under Xvfb, 1280×800
# Needs what launch-scripts/setup-python.sh installs (the viewer, Xvfb). Look
# at both before committing them.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
source "$here/lib/tlroa.sh"
tlroa_build
out="$tlroa_repo/assets/readme"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$TLROA" plot --preset paper-eq19 --figure answer --prefix answer --out-dir "$tmp" >/dev/null
cp "$tmp/answer-answer.png" "$out/answer-paper-eq19.png"
venv="$("$here/setup-python.sh" | tail -n 1)"
XDG_CONFIG_HOME="$tmp" "$venv/bin/rerun" analytics disable >/dev/null 2>&1
# In a private network namespace: the viewer reaches nothing but loopback.
"$here/netns-run.sh" env XDG_RUNTIME_DIR="$tmp" XDG_CONFIG_HOME="$tmp" \
  timeout 120 xvfb-run -a -s "-screen 0 1280x800x24" "$venv/bin/rerun" \
  "$tlroa_repo/recordings/later-window-reentry.rrd" --screenshot-to "$tmp/viewer.png" \
  --window-size 1280x800 --bind 127.0.0.1 >/dev/null 2>&1 || true
[[ -f "$tmp/viewer.png" ]] || { echo "readme-pictures.sh: no screenshot from the viewer" >&2; exit 1; }
# The viewer renders at 2x; the README shows 1280 px.
"$venv/bin/python" -c 'import sys; from PIL import Image; Image.open(sys.argv[1]).convert("RGB").resize((1280, 800), Image.LANCZOS).save(sys.argv[2], optimize=True)' \
  "$tmp/viewer.png" "$out/viewer-later-window-reentry.png"
ls -l "$out"
