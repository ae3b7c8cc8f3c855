#!/usr/bin/env bash
# Every benchmark on the GPU in one table (issue 18): run this the day a GPU machine is lent.
# The table goes to the terminal and to bench-all-YYYY-MM-DD-HHMM.txt (progress lines stay on stderr).
set -euo pipefail

cd "$(dirname "$0")/.."
if [[ -x .venv/bin/otas-logs ]]; then
    otas=.venv/bin/otas-logs
else
    otas=otas-logs
fi
out="bench-all-$(date +%Y-%m-%d-%H%M).txt"
"$otas" bench all --device cuda "$@" | tee "$out"
echo "table saved in $out" >&2
