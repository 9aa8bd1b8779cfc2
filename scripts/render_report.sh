#!/usr/bin/env bash
# Render an imucal pipeline report in headless Chromium and save a screenshot.
#
#   scripts/render_report.sh REPORT.html [SCREENSHOT.png] [WIDTHxHEIGHT]
#
# Default screenshot: REPORT.png beside the report; default window 1280x4000 pixels.
# Needs Chromium (Debian: `apt-get install -y chromium`); $CHROMIUM overrides the binary
# (default: chromium from PATH, or /usr/bin/chromium). .ci/run installs it; the test
# tests/test_report_render.py skips when Chromium is absent.
#
# Chromium runs with a fresh, empty profile and with every background network feature
# off, so the screenshot shows what the file alone renders (the report embeds its figures
# and fetches nothing).
set -euo pipefail

if [[ $# -lt 1 || $# -gt 3 ]]; then
  echo "usage: $0 REPORT.html [SCREENSHOT.png] [WIDTHxHEIGHT]" >&2
  exit 2
fi
report="$1"
if [[ ! -f "$report" ]]; then
  echo "Error: $report: no such file" >&2
  exit 1
fi
shot="${2:-${report%.html}.png}"
size="${3:-1280x4000}"
browser="${CHROMIUM:-$(command -v chromium || echo /usr/bin/chromium)}"
if [[ ! -x "$browser" ]]; then
  echo "Error: Chromium not found (install it: apt-get install -y chromium, or set CHROMIUM)" >&2
  exit 1
fi
profile="$(mktemp -d)"
trap 'rm -rf -- "$profile"' EXIT
abs_report="$(cd "$(dirname "$report")" && pwd)/$(basename "$report")"
abs_shot="$(mkdir -p "$(dirname "$shot")" && cd "$(dirname "$shot")" && pwd)/$(basename "$shot")"
rm -f -- "$abs_shot"
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --hide-scrollbars --user-data-dir="$profile" --window-size="${size/x/,}" \
  --screenshot="$abs_shot" "file://$abs_report" >/dev/null 2>&1 || true
if [[ ! -s "$abs_shot" ]]; then
  echo "Error: Chromium wrote no screenshot of $report" >&2
  exit 1
fi
echo "$abs_shot"
