#!/usr/bin/env bash
# Set up .venv (first run only), reduce the shipped case-3 flight, write its report and
# show the result.
# Usage: scripts/demo.sh [BAG] [OUT]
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
echo "report:  $out/report.html (open it in a browser)"
