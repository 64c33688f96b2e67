#!/usr/bin/env bash
# The real-time tests N times in a row (default 5) with a busy loop holding one core throughout:
# what the real-time pass must hold on a loaded 2-core machine (issue 30).
#   tests/realtime_under_load.sh [N]     (after ./rig has made .venv)
set -uo pipefail
cd "$(dirname "$0")/.."
python3 -c 'while True: pass' &
busy=$!
trap 'kill "$busy"' EXIT
failed=0
for i in $(seq 1 "${1:-5}"); do
    t0=$(date +%s)
    .venv/bin/python -m pytest -q -p no:cacheprovider --ignore=tests/vcan -m realtime | tail -n 1
    status=${PIPESTATUS[0]}
    [ "$status" = 0 ] || failed=$((failed + 1))
    echo "realtime under load: repeat $i, exit $status, $(( $(date +%s) - t0 )) s"
done
echo "realtime under load: $failed of ${1:-5} repeats failed"
[ "$failed" = 0 ]
