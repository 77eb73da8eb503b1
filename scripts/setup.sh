#!/usr/bin/env bash
# Create .venv (if needed), install kew_estimator with its pinned dependencies and compile
# the filter's numeric kernels once, so that the first real start is not a minute long.
# Usage: scripts/setup.sh [--test]
#   --test  adds the test-only dependencies (requirements-test.txt) and Debian's chromium
#           for the monitor's browser test (installed with apt-get when missing and root).
# PYTHON=python3.11 picks the interpreter the environment is made with.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
test_mode=0
[ "${1:-}" = "--test" ] && test_mode=1
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $("$PY" --version 2>&1)"
  "$PY" -m venv .venv
fi
req=requirements.txt
[ "$test_mode" = 1 ] && req=requirements-test.txt
stamp=".venv/.installed-$(cat "$req" requirements.txt setup.py pyproject.toml \
  | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  echo "setup: installing the pinned dependencies of $req (a few minutes the first time)"
  start=$SECONDS
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
  echo "setup: installed in $(( SECONDS - start )) s"
  touch "$stamp"
fi

if [ "$test_mode" = 1 ] && ! command -v chromium > /dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null; then
    echo "setup: installing Debian's chromium for the monitor's browser test"
    start=$SECONDS
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium > /dev/null
    echo "setup: chromium installed in $(( SECONDS - start )) s"
  else
    echo "setup: chromium is missing and this is not root with apt-get:" \
         "the browser test will be skipped (apt-get install chromium to run it)"
  fi
fi

# numba compiles the kernels on their first call and caches them beside the sources; do
# it here, announced and timed, rather than silently in the first node or reduce
warm=.venv/.warm-$(cat kew_estimator/core/*.py kew_estimator/io/*.py | sha256sum | cut -c1-16)
if [ ! -f "$warm" ]; then
  echo "setup: compiling the filter's numeric kernels (about a minute, once per install)"
  start=$SECONDS
  .venv/bin/python -c "from kew_estimator.core.params import load_params
from kew_estimator.core.estimator import warm_up
warm_up(load_params('config/reference.yaml'))"
  echo "setup: kernels compiled in $(( SECONDS - start )) s"
  rm -f .venv/.warm-*
  touch "$warm"
fi
