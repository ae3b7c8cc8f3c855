#!/usr/bin/env bash
# Time the reference and otas-logs alternately on the same 2-core machine (the speed targets of
# issue 18 are ratios to the reference, and this machine's speed drifts by 10-20% between minutes).
# Usage: tools/reference_check/side_by_side.sh WORK_DIR [ROUNDS] [refine|norefine]  (after run.sh)
set -euo pipefail
work=$(realpath "$1"); rounds=${2:-3}; mode=${3:-norefine}
here=$(realpath "$(dirname "$0")"); otas="$(pwd)/.venv/bin"
flags=(); [ "$mode" = norefine ] && flags=(--no-refine)
for round in $(seq "$rounds"); do
    (cd "$work" && PYTHONPATH="$work/src_HEAD/src" env/bin/python "$here/time_ref.py" \
        "cfg_small_$mode.json" images/drive_1280x720_0.png 4 2>/dev/null | grep -v "^\[OTAS\]" | sed "s/^/round $round reference: /")
    "$otas/otas-logs" bench --preset small "${flags[@]}" --weights random --device cpu --size 1280x720 \
        --frames 8 --json 2>/dev/null \
        | "$otas/python" -c "import json,sys; r=json.load(sys.stdin); print(f'round $round otas-logs: {r[\"seconds\"] / r[\"frames\"]:.3f} s/frame (batches of {r[\"batch_size\"]})')"
done
