"""Run the reference OTAS code (github SimonSchwaiger/otas; HEAD or 6aec2d4) on images; save what it computes.

Usage (the reference's src/ on PYTHONPATH, in the scratch environment): run_ref.py [--clip-fp16] CONFIG.json OUT_DIR IMAGE...
"""
import os, sys
from pathlib import Path
import numpy as np

args = sys.argv[1:]
clip_fp16 = args[0] == "--clip-fp16"  # CLIP as OpenAI's clip.load builds it on CUDA, here on the CPU
config_path, out_dir, *images = args[1:] if clip_fp16 else args
os.environ["OTAS_CONFIG_PATH"] = config_path
import torch
import packaging.version  # the vendored clip.py uses it without importing it
torch.set_num_threads(2)
from PIL import Image
import model as ref  # noqa: E402  (src/ on PYTHONPATH; builds the featurizer at import)
import vision_utils  # noqa: E402

# HEAD wraps the pipes in an OTASFeaturizer object; 6aec2d4 has them as module functions
featurizer = getattr(vision_utils, "featurizer", vision_utils)
from foundation_models.dinov2.vision_transformer import vit_small  # noqa: E402

cfg = ref.config
if clip_fp16:  # the reference's own conversion (clip.load skips it on CPU only by calling .float())
    from foundation_models.maskclip_onnx.model import convert_weights  # noqa: E402
    convert_weights(featurizer.clip_model)
# the vendored DINOv2 loads with strict=False: check that every key of the file was used
check = vit_small(**cfg["dinov2_params"])
missing, unexpected = check.load_state_dict(torch.load(cfg["dinov2_model_path"], weights_only=True), strict=False)
assert not missing and not unexpected, (missing, unexpected)
POS, NEG = ["gravel road", "dirt path"], ["sky", "grass", "tree"]
lm, sm = ref.language_map(cfg), ref.semantic_mask(cfg)
out = Path(out_dir); out.mkdir(parents=True, exist_ok=True)
for path in images:
    img = Image.open(path).convert("RGB")
    with torch.no_grad():
        dino = featurizer.dinov2_pipe(img)["x_norm_patchtokens"][0].float().numpy()
        clip = featurizer.clip_pipe(img)["features"][0].permute(1, 2, 0).numpy()
        text = np.stack([featurizer.clip_encode_text(p)["features"].numpy() for p in POS + NEG])
        emb = lm.embed_image(img, ret_dict=True)
        sim = sm.similarity(emb["pooled_embeddings"], POS, NEG).numpy()
        if cfg["enable_mask_refinement"]:
            d = sm.binary_mask_refined(emb["pooled_embeddings"], POS, NEG, original_img=img, ret_dict=True)
            mask, prompt = d["mask"], d["input_mask"]
        else:
            mask = sm.binary_mask_interpolated(emb["pooled_embeddings"], POS, NEG, original_img=img)
            prompt = np.zeros(0)
    np.savez(out / (Path(path).stem + ".npz"), dino=dino, clip=clip, text=text,
             labels=emb["dino_clusters"].numpy(), pooled=emb["pooled_embeddings"].numpy(),
             similarity=sim, mask=np.asarray(mask), prompt=prompt)
    print(path, dino.shape, clip.shape, emb["dino_clusters"].shape, np.asarray(mask).shape, flush=True)
