#!/usr/bin/env bash
# Compare otas-logs with the reference OTAS code, array by array (see README.md here).
# Usage: tools/reference_check/run.sh REFERENCE_CHECKOUT WORK_DIR   (run from the project root)
set -euo pipefail
ref=$(realpath "$1"); work=$(realpath -m "$2"); here=$(realpath "$(dirname "$0")")
project=$(pwd); otas="$project/.venv/bin"
mkdir -p "$work"; cd "$work"
if [ ! -x env/bin/python ]; then  # the scratch environment: the reference's dependencies, not ours
    python3 -m venv env
    env/bin/pip install -q "torch==2.14.1" "torchvision==0.29.1" wheel
    # the reference's CLIP imports pkg_resources.packaging (gone in setuptools 70); torch 2.14.1
    # declares setuptools>=77 but runs with 69, so pip only warns about the conflict
    env/bin/pip install -q "setuptools<70"
    SAM2_BUILD_CUDA=0 env/bin/pip install -q --no-build-isolation "sam2>=1.1"
    env/bin/pip install -q "scikit-learn==1.5.2" ftfy regex tqdm pillow opencv-python-headless scipy
    env/bin/pip install -q open3d  # the reference's voxeliser (OTAS Spatial)
    env/bin/pip install -q "setuptools<70"  # again: resolving open3d's dependencies upgrades it for torch
fi
for commit in HEAD 6aec2d4; do
    rm -rf "src_$commit"; mkdir "src_$commit"
    git -C "$ref" archive "$commit" src | tar -x -C "src_$commit"
done
rm -rf ref out spatial keyframes images  # this run's outputs only: nothing stale is compared
mkdir -p ref out spatial
"$otas/python" "$here/make_weights.py" weights
for size in 1280x720 640x480 512x512; do
    "$otas/otas-logs" sample "logs/drive_$size.mcap" --frames 3 --size "$size" --overwrite > /dev/null
done
"$otas/python" "$here/export_frames.py"
env/bin/python "$here/make_configs.py" src_HEAD/src weights
run_ref() { local src=$1; shift; PYTHONPATH="$work/$src" env/bin/python "$here/run_ref.py" "$@" images/*.png > /dev/null; }
run_ref src_HEAD/src cfg_small_norefine.json ref/small_norefine
run_ref src_HEAD/src cfg_large_norefine.json ref/large_norefine
run_ref src_HEAD/src cfg_small_refine.json ref/small_refine_head
run_ref src_6aec2d4/src cfg_small_refine.json ref/small_refine_6aec2d4
run_ref src_HEAD/src cfg_orfd_norefine.json ref/orfd_norefine
run_ref src_HEAD/src cfg_large_refine.json ref/large_refine_head
run_ref src_HEAD/src cfg_rellis_norefine.json ref/rellis_norefine
run_ref src_HEAD/src --clip-fp16 cfg_small_norefine.json ref/small_norefine_clip_fp16  # its GPU CLIP
status=0  # every comparison runs; any beyond its tolerance makes the exit status 1
results="$work/results.md"; : > "$results"  # every comparison's table, for docs/reference-check.md
errors="$work/errors.log"; : > "$errors"
record() {  # run one comparison; its table goes to the results, its verdict too when it fails
    local rc; set +e; "$@" 2> "$work/last.err" | tee -a "$results"; rc=${PIPESTATUS[0]}; set -e
    cat "$work/last.err" >> "$errors"; echo >> "$results"
    if [ "$rc" -ne 0 ]; then
        status=1; echo "**Failed** (exit $rc): $(tail -n 1 "$work/last.err")" >> "$results"; echo >> "$results"
    fi
}
compare() { record "$otas/python" "$here/compare.py" "$@"; }
compare small norefine ref/small_norefine
compare small norefine ref/small_norefine alignment.kmeans=sklearn
compare large norefine ref/large_norefine
compare orfd norefine ref/orfd_norefine
compare small norefine ref/small_norefine_clip_fp16 encoders.clip_weights=fp16
compare large refine ref/large_refine_head refine.mask_prompt=binary_cells  # SAM 2.1-L, HEAD's prompt
# rellis with the reference's 224 px CLIP (it cannot run 1024 px) and its mask threshold 0.5
compare rellis norefine ref/rellis_norefine encoders.language_short_side_px=224 prompts.threshold=0.5
compare small refine ref/small_refine_head refine.mask_prompt=binary_cells
compare small refine ref/small_refine_6aec2d4
for size in 1280x720 640x480 512x512; do
    for mode in norefine refine; do
        flags=(); [ "$mode" = norefine ] && flags=(--no-refine)
        "$otas/otas-logs" annotate "logs/drive_$size.mcap" -o "out/drive_${size}_$mode.mcap" --weights weights \
            --device cpu --preset small "${flags[@]}" --prompt "gravel road" --prompt "dirt path" \
            --negative sky --negative grass --negative tree --overwrite > /dev/null 2>&1
        refdir=ref/small_norefine; [ "$mode" = refine ] && refdir=ref/small_refine_6aec2d4
        record "$otas/python" "$here/compare_annotate.py" "out/drive_${size}_$mode.mcap" "$refdir" "drive_$size"
    done
done
# OTAS Spatial end to end: 12 keyframes of a 640x480 drive, the reference's map against ours
"$otas/otas-logs" sample spatial/drive_640x480.mcap --frames 12 --size 640x480 --overwrite > /dev/null
"$otas/python" "$here/export_keyframes.py" spatial/drive_640x480.mcap keyframes
for preset in spatial tartanair; do
    PYTHONPATH="$work/src_HEAD/src" env/bin/python "$here/run_ref_spatial.py" "cfg_${preset}_norefine.json" keyframes "ref/$preset.npz" > /dev/null
done
spatial() { record "$otas/python" "$here/compare_spatial.py" spatial/drive_640x480.mcap "$@"; }
spatial ref/spatial.npz exact --set 'spatial.cell_depth="reference"'
spatial ref/spatial.npz report  # the paper's median depth per cell: differs by design (docs/parity.md)
spatial ref/tartanair.npz exact --preset tartanair --set 'spatial.cell_depth="reference"'
# the measured tables, for the docs: docs/parity.md quotes nothing by hand
{ echo "# Reference check: the last measured run"; echo
  echo "Written by \`tools/reference_check/run.sh\` (do not edit): otas-logs $(git -C "$project" describe --always --dirty)"
  echo "against the reference $(git -C "$ref" rev-parse --short HEAD) and 6aec2d4, on the CPU in fp32 (fp16 CLIP where a row says so), $(date -u +%F)."
  echo "Exit status $status (0: every comparison within its tolerance)."; echo; cat "$results"; } > "$project/docs/reference-check.md.tmp"
mv "$project/docs/reference-check.md.tmp" "$project/docs/reference-check.md"
exit $status
