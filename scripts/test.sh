#!/usr/bin/env bash
# Set up .venv with the pinned dependencies (first run only) and run the test suite.
# Usage: scripts/test.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --test
# private DDS domain per run so parallel runs on one machine do not see each other
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 100 ))}
exec .venv/bin/python -m pytest -q "$@" test
