"""Time the reference OTAS code per frame: the side of ``otas-logs bench`` the speed targets compare with.

Usage (the reference's src/ on PYTHONPATH, in the scratch environment of run.sh):
    time_ref.py CONFIG.json IMAGE [REPEATS]
Prints the median seconds per frame of ``embed_image`` plus the mask (refined when the config says so),
after one warm-up frame, with 2 torch threads as otas-logs uses on the 2-core machine.
"""
import os, statistics, sys, time

config_path, image, *rest = sys.argv[1:]
repeats = int(rest[0]) if rest else 5
os.environ["OTAS_CONFIG_PATH"] = config_path
import torch
import packaging.version  # noqa: F401  (the vendored clip.py uses it without importing it)
torch.set_num_threads(2)
from PIL import Image
import model as ref  # noqa: E402  (src/ on PYTHONPATH; builds the featurizer at import)

cfg = ref.config
POS, NEG = ["road", "gravel"], ["sky", "grass"]  # otas-logs' BENCH_PROMPTS
lm, sm = ref.language_map(cfg), ref.semantic_mask(cfg)
img = Image.open(image).convert("RGB")


def one_frame() -> float:
    start = time.perf_counter()
    with torch.no_grad():
        emb = lm.embed_image(img, ret_dict=True)
        if cfg["enable_mask_refinement"]:
            sm.binary_mask_refined(emb["pooled_embeddings"], POS, NEG, original_img=img, ret_dict=True)
        else:
            sm.binary_mask_interpolated(emb["pooled_embeddings"], POS, NEG, original_img=img)
    return time.perf_counter() - start


one_frame()  # warm-up: text embeddings, allocator
times = [one_frame() for _ in range(repeats)]
print(f"{image}: {img.size[0]}x{img.size[1]}, refine {cfg['enable_mask_refinement']}, "
      f"median {statistics.median(times):.3f} s/frame (min {min(times):.3f}, {repeats} frames)")
