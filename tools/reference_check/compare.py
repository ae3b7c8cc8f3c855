"""otas-logs (the library, --weights DIR) against the reference's saved outputs, image by image.

Exits 1 when a difference exceeds its tolerance: tokens and dense CLIP 1e-4 (values of order 4),
text directions 1e-5, labels 99% equal, similarity 1e-4, masks 0.1% of pixels. With
``encoders.clip_weights=fp16`` (against ``run_ref.py --clip-fp16``) two fp16 computations meet:
dense CLIP 5e-2, text directions 1e-3, similarity 2e-2, masks 1% of pixels."""
import sys
from pathlib import Path
import numpy as np
import torch

from otas_logs.config import load_preset
from otas_logs.jobs.features import compute_features, read_rgb_image
from otas_logs.models.build import build_encoders
from otas_logs.models.runtime import Runtime
from otas_logs.models.weights import WeightsSource
from otas_logs.stages.prompting import PromptSet

preset_name, refine, ref_dir, *overrides = sys.argv[1:]
torch.set_num_threads(2)
preset = load_preset(preset_name, overrides, refine=refine == "refine")
encoders = build_encoders(preset, WeightsSource("dir", Path("weights").resolve()), Runtime(torch.device("cpu"), "fp32"))
prompts = PromptSet.from_config(preset.prompts, positive=("gravel road", "dirt path"), negative=("sky", "grass", "tree"))
rows = []
for ref_path in sorted(Path(ref_dir).glob("*.npz")):
    ref = np.load(ref_path)
    rgb = read_rgb_image(Path("images") / (ref_path.stem + ".png"))
    ours = compute_features(rgb, preset, encoders, prompts).arrays
    unit = lambda a: a / np.linalg.norm(a, axis=-1, keepdims=True)
    dino = np.abs(ours["dino_tokens"].reshape(-1, 384) - ref["dino"]).max()
    clip = np.abs(ours["clip_dense"] - ref["clip"]).max() if ours["clip_dense"].shape == ref["clip"].shape else np.inf
    text = np.abs(unit(ours["text"]) - unit(ref["text"])).max()
    labels = (ours["labels"] == ref["labels"].astype(np.uint8)).mean()
    sim = np.abs(ours["similarity"] - ref["similarity"]).max()
    mask_diff = (ours["mask"].astype(bool) != ref["mask"].astype(bool))
    rows.append((ref_path.stem, dino, np.abs(ref["dino"]).max(), clip, np.abs(ref["clip"]).max(), text, labels, sim, int(mask_diff.sum()), mask_diff.size))
print(f"{preset_name} {refine} {' '.join(overrides)}")
print("| image | DINO tokens max diff (max abs) | dense CLIP max diff (max abs) | text directions max diff | labels equal | similarity max diff | mask pixels differing |")
print("|---|---|---|---|---|---|---|")
for r in rows:
    print(f"| {r[0]} | {r[1]:.2e} ({r[2]:.1f}) | {r[3]:.2e} ({r[4]:.1f}) | {r[5]:.2e} | {r[6]*100:.1f}% | {r[7]:.2e} | {r[8]} of {r[9]} |")
fp16 = any(o.replace(" ", "") in ("encoders.clip_weights=fp16", 'encoders.clip_weights="fp16"') for o in overrides)
clip_tol, text_tol, sim_tol, mask_share = (5e-2, 1e-3, 2e-2, 1e-2) if fp16 else (1e-4, 1e-5, 1e-4, 1e-3)
failed = [
    r[0]
    for r in rows
    if not (r[1] <= 1e-4 and r[3] <= clip_tol and r[5] <= text_tol and r[6] >= 0.99 and r[7] <= sim_tol and r[8] <= mask_share * r[9])
]
if failed:
    sys.exit(f"beyond tolerance: {', '.join(failed)}")
