#!/usr/bin/env bash
# Create .venv (if needed) and install kew_estimator with its pinned dependencies.
# Usage: scripts/setup.sh [--test]   (--test adds the test-only dependencies)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
req=requirements.txt
[ "${1:-}" = "--test" ] && req=requirements-test.txt
stamp=".venv/.installed-$(cat "$req" requirements.txt setup.py | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
  touch "$stamp"
fi
