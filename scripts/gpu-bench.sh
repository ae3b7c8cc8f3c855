#!/usr/bin/env bash
# Every benchmark on the GPU in one table (issue 18): run this the day a GPU machine is lent.
# The table goes to the terminal and to bench-all-YYYY-MM-DD-HHMM.txt in the current folder
# (progress lines stay on stderr). Extra arguments go to `otas-logs bench all`; the last --device
# wins, so `scripts/gpu-bench.sh --device cpu --quick` checks the script on a CPU.
set -euo pipefail

out="$PWD/bench-all-$(date +%Y-%m-%d-%H%M).txt"
root="$(cd "$(dirname "$0")/.." && pwd)"
if [[ -x "$root/.venv/bin/otas-logs" ]]; then
    otas="$root/.venv/bin/otas-logs"
else
    otas=otas-logs
fi
"$otas" bench all --device cuda "$@" | tee "$out"
echo "table saved in $out" >&2
