"""Random weights written in the original checkpoint formats (Meta's DINOv2 .pth, OpenAI's
TorchScript ViT-B-16.pt with fp16 values), for --weights DIR."""

from __future__ import annotations

import warnings
from pathlib import Path

import torch


class _Holder(torch.nn.Module):
    """A module tree that only carries tensors, to write a TorchScript archive with given keys."""


def torchscript_archive(state: dict[str, torch.Tensor], path: Path) -> None:
    root = _Holder()
    for key, value in state.items():
        *parents, leaf = key.split(".")
        node = root
        for name in parents:
            if not hasattr(node, name):
                node.add_module(name, _Holder())
            node = getattr(node, name)
        node.register_buffer(leaf, value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        torch.jit.save(torch.jit.script(root), str(path))


def meta_dinov2_state(model: torch.nn.Module, cls_pos: torch.Tensor) -> dict[str, torch.Tensor]:
    """timm's DINOv2 reg4 state in Meta's layout: pos_embed carries a cls entry, the registers are
    ``register_tokens``, plus ``mask_token``."""
    state = {k: v.clone() for k, v in model.state_dict().items()}
    meta = {k: v for k, v in state.items() if k not in ("cls_token", "reg_token", "pos_embed")}
    meta["cls_token"] = state["cls_token"] - cls_pos
    meta["pos_embed"] = torch.cat([cls_pos, state["pos_embed"]], dim=1)
    meta["register_tokens"] = state["reg_token"]
    meta["mask_token"] = torch.zeros(1, 384)
    return meta


def openai_clip_state(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """open_clip's ViT-B-16 state as OpenAI ships it: fp16 values and three hyper-parameter entries."""
    state = {k: v.half() if v.is_floating_point() else v for k, v in model.state_dict().items()}
    state.update(
        input_resolution=torch.tensor(224), context_length=torch.tensor(77), vocab_size=torch.tensor(49408)
    )
    return state


def write_original_checkpoints(directory: Path, seed: int) -> Path:
    """DINOv2 and CLIP checkpoint files of seeded random models in ``directory``."""
    import open_clip
    import timm

    from otas_logs.models.weights import seeded

    directory.mkdir(parents=True, exist_ok=True)
    with seeded(seed):
        dino = timm.create_model("vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0)
        clip = open_clip.create_model("ViT-B-16", pretrained=None, force_quick_gelu=True)
        cls_pos = torch.randn(1, 1, 384) * 0.02
    torch.save(meta_dinov2_state(dino, cls_pos), directory / "dinov2_vits14_reg4_pretrain.pth")
    torchscript_archive(openai_clip_state(clip), directory / "ViT-B-16.pt")
    return directory
