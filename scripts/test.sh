#!/usr/bin/env bash
# Set up .venv with the pinned dependencies (first run only), then lint (ruff), check the
# core's types (mypy) and run the tests (pytest, with any arguments given). Exits
# non-zero when any of the three fails; all three run regardless.
# Usage: scripts/test.sh [--quick] [pytest args...]
#   scripts/test.sh                      everything
#   scripts/test.sh --quick              the quick subset: no DDS processes, no colcon
#                                        build, no browser, nothing over ~10 s
#                                        (-m 'not (dds or colcon or browser or slow)')
#   scripts/test.sh test/test_model.py   one file (any pytest arguments work)
# VENV=path runs with that environment as it is, without setting up .venv.
set -uo pipefail
cd "$(dirname "$0")/.."
quick=()
if [ "${1:-}" = "--quick" ]; then
  shift
  quick=(-m 'not (dds or colcon or browser or slow)')
fi
if [ -z "${VENV:-}" ]; then
  bash scripts/setup.sh --test || exit $?
  VENV=.venv
fi
# private DDS domain per run so parallel runs on one machine do not see each other
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 100 ))}
failed=()
echo '== ruff check'
"$VENV/bin/ruff" check . || failed+=(ruff)
echo '== mypy'
"$VENV/bin/mypy" || failed+=(mypy)
echo '== pytest'
"$VENV/bin/python" -m pytest -q "${quick[@]}" "$@"
rc=$?
[ "$rc" = 0 ] || failed+=("pytest (exit $rc)")
if [ ${#failed[@]} -gt 0 ]; then
  echo "test.sh: failed: ${failed[*]}"
  [ "$rc" = 0 ] && rc=1
fi
exit "$rc"
