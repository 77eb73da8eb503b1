#!/usr/bin/env bash
# Set up .venv (first run only), reduce the shipped case-3 flight, write its report and
# show the result: the report opens in a browser where one is available ($BROWSER, else
# xdg-open on a desktop session), else the script says where the file is.
# Usage: scripts/demo.sh [BAG] [OUT]   (NO_BROWSER=1: never open a browser)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bag=${1:-bags/case3}
out=${2:-out/$(basename "$bag")}
.venv/bin/kew-estimator reduce "$bag" --params config/reference.yaml --out "$out" --report
if [ -f ../shared/tools/check_outputs.py ]; then
  .venv/bin/python ../shared/tools/check_outputs.py "$out"
fi
echo "outputs: $out/estimates.csv, $out/summary.json, $out/estimates.mcap"
report="$(cd "$out" && pwd)/report.html"
echo "report:  $report"

# The browser runs detached, with its output to /dev/null, so the script ends now.
open_with() {
  nohup "$@" "$report" >/dev/null 2>&1 &
  echo "opened it with $1"
}
if [ -n "${NO_BROWSER:-}" ]; then
  echo "open it in a browser: file://$report"
elif [ -n "${BROWSER:-}" ]; then
  # $BROWSER may list several commands separated by ':' (as Python's webbrowser reads it)
  IFS=: read -r -a browsers <<< "$BROWSER"
  opened=
  for b in "${browsers[@]}"; do
    if command -v "${b%% *}" >/dev/null 2>&1; then
      # shellcheck disable=SC2086  # a command with its arguments
      open_with ${b}
      opened=1
      break
    fi
  done
  [ -n "$opened" ] || echo "no browser of \$BROWSER ($BROWSER) found; open it: file://$report"
elif { [ -n "${DISPLAY:-}" ] || [ -n "${WAYLAND_DISPLAY:-}" ]; } \
    && command -v xdg-open >/dev/null 2>&1; then
  open_with xdg-open
elif [ "$(uname)" = Darwin ]; then
  open_with open
else
  echo "no browser here (no \$BROWSER, no desktop session); open it where there is one:"
  echo "  file://$report (self-contained: the file alone is enough)"
fi
