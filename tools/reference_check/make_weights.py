"""Random weights in the original checkpoint formats, for running the reference and otas-logs side by side."""
import sys, warnings
from pathlib import Path
import torch

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
torch.manual_seed(20261216)

import timm, open_clip
# DINOv2 ViT-S/14 reg4 in Meta's layout
dino = timm.create_model("vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0)
state = {k: v.clone() for k, v in dino.state_dict().items()}
cls_pos = torch.randn(1, 1, 384) * 0.02
with torch.no_grad():  # layer scale 1e-5 at init would make the blocks nearly identity: use 0.1..1
    for k in state:
        if k.endswith(".gamma"):
            state[k] = torch.rand_like(state[k]) * 0.9 + 0.1
meta = {k: v for k, v in state.items() if k not in ("cls_token", "reg_token", "pos_embed")}
meta["cls_token"] = state["cls_token"] - cls_pos
meta["pos_embed"] = torch.cat([cls_pos, state["pos_embed"]], dim=1)
meta["register_tokens"] = state["reg_token"]
meta["mask_token"] = torch.zeros(1, 384)
torch.save(meta, out / "dinov2_vits14_reg4_pretrain.pth")

# CLIP ViT-B/16 as OpenAI's TorchScript archive, fp16 values
clip = open_clip.create_model("ViT-B-16", pretrained=None, force_quick_gelu=True)
cstate = {k: v.half() if v.is_floating_point() else v for k, v in clip.state_dict().items()}
cstate.update(input_resolution=torch.tensor(224), context_length=torch.tensor(77), vocab_size=torch.tensor(49408))

class Holder(torch.nn.Module):
    pass

root = Holder()
for key, value in cstate.items():
    *parents, leaf = key.split(".")
    node = root
    for name in parents:
        if not hasattr(node, name):
            node.add_module(name, Holder())
        node = getattr(node, name)
    node.register_buffer(leaf, value)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    torch.jit.save(torch.jit.script(root), str(out / "ViT-B-16.pt"))

# SAM 2.1 Hiera-T and Hiera-L
from sam2.build_sam import build_sam2
for config, name in (("t", "tiny"), ("l", "large")):
    sam = build_sam2(f"configs/sam2.1/sam2.1_hiera_{config}.yaml", None, device="cpu")
    torch.save({"model": sam.state_dict()}, out / f"sam2.1_hiera_{name}.pt")
print("wrote", sorted(p.name for p in out.iterdir()))
