"""DINOv2 ViT-S/14 with 4 registers through timm: final-norm patch tokens, prefix tokens dropped."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import torch

from otas_logs.config.preset import PosEmbedResize, ResizeKernel
from otas_logs.errors import ModelLoadError, one_line
from otas_logs.models.catalog import ModelSpec
from otas_logs.models.pos_embed import OFFSET_RULE, PosEmbedRule, pos_embed_rule, resize_grid_pos_embed
from otas_logs.models.preprocess import IMAGENET_MEAN, IMAGENET_STD, check_image_batch, normalize, resize
from otas_logs.models.runtime import Runtime
from otas_logs.models.vit_blocks import dinov2_block
from otas_logs.models.weights import WeightsSource, from_hub, local_checkpoint, read_checkpoint, seeded

if TYPE_CHECKING:
    from timm.models.vision_transformer import VisionTransformer

__all__ = ["Dinov2Encoder", "build_dinov2", "load_meta_dinov2_checkpoint"]


class Dinov2Encoder:
    """Patch tokens of a square ``input_size_px`` view of each frame (the image is squashed)."""

    accepts_uint8 = True  # the 8-bit resize reads the frames' bytes (protocols)

    def __init__(
        self,
        model: VisionTransformer,
        runtime: Runtime,
        *,
        input_size_px: int,
        model_id: str,
        pos_rule: PosEmbedRule = OFFSET_RULE,
        resize_kernel: ResizeKernel = "bilinear",
    ) -> None:
        self.model = model.to(runtime.device).eval()
        self.runtime = runtime
        self.input_size_px = input_size_px
        self.model_id = model_id
        self.feature_dim = int(model.embed_dim)
        self.patch_px = int(model.patch_embed.patch_size[0])
        self.pos_rule = pos_rule
        self.resize_kernel = resize_kernel

    def grid_size(self, height: int, width: int) -> tuple[int, int]:
        n = self.input_size_px // self.patch_px
        return n, n

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB, uint8 levels or float in [0, 1] -> (B, n, n, 384) float32 final-norm
        patch tokens."""
        check_image_batch(images)
        size = self.input_size_px
        x = normalize(resize(images, size, size, self.resize_kernel), IMAGENET_MEAN, IMAGENET_STD)
        with self.runtime.inference():
            tokens = self.forward_tokens(x)
        return tokens.float()

    def forward_tokens(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised (B, 3, h*14, w*14) input -> (B, h, w, C) tokens, the original positional rule."""
        m = self.model
        pos_embed, cls_token = m.pos_embed, m.cls_token
        assert pos_embed is not None and cls_token is not None, "DINOv2 has a class token and positions"
        patches = m.patch_embed.proj(x)  # (B, C, h, w)
        batch, channels, h, w = patches.shape
        tokens = m.patch_embed.norm(patches.flatten(2).transpose(1, 2))
        tokens = tokens + resize_grid_pos_embed(pos_embed[0], h, w, self.pos_rule).to(tokens.dtype)
        prefix = [cls_token.expand(batch, -1, -1)]
        if m.reg_token is not None:
            prefix.append(m.reg_token.expand(batch, -1, -1))
        seq = m.norm_pre(torch.cat([*(p.to(tokens.dtype) for p in prefix), tokens], dim=1))
        for block in m.blocks:
            seq = dinov2_block(seq, block)
        seq = m.norm(seq)
        return seq[:, m.num_prefix_tokens :].reshape(batch, h, w, channels)


def build_dinov2(
    spec: ModelSpec,
    source: WeightsSource,
    runtime: Runtime,
    *,
    input_size_px: int,
    pos_embed: PosEmbedResize = "offset",
    resize_kernel: ResizeKernel = "bilinear",
) -> Dinov2Encoder:
    import timm  # noqa: PLC0415  (heavy; only when a model is built)
    from timm.models.vision_transformer import VisionTransformer  # noqa: PLC0415

    if source.kind == "hub":
        model = from_hub(spec, source, lambda: timm.create_model(spec.hub_id, pretrained=True, num_classes=0))
    else:
        with seeded(source.seed):
            model = timm.create_model(spec.architecture, pretrained=False, num_classes=0)
    if not isinstance(model, VisionTransformer):  # every DINOv2 of the catalog is one
        raise ModelLoadError(f"{spec.architecture}: timm built a {type(model).__name__}, not a ViT")
    if source.kind == "dir":
        load_meta_dinov2_checkpoint(model, local_checkpoint(spec, source))
    return Dinov2Encoder(
        model,
        runtime,
        input_size_px=input_size_px,
        model_id=f"timm/{spec.hub_id}",
        pos_rule=pos_embed_rule(pos_embed),
        resize_kernel=resize_kernel,
    )


def load_meta_dinov2_checkpoint(model: VisionTransformer, path: Path) -> None:
    """Meta's plain state dict (``dinov2_vits14_reg4_pretrain.pth``, read with ``weights_only=True``),
    mapped by timm's filter."""
    from timm.models.vision_transformer import checkpoint_filter_fn  # noqa: PLC0415

    state = read_checkpoint(path)
    try:
        if not isinstance(state, dict):
            raise ValueError(f"it holds a {type(state).__name__}, not a state dict")
        model.load_state_dict(checkpoint_filter_fn(state, model), strict=True)
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as err:
        detail = one_line(err)[:300]
        raise ModelLoadError(f"{path}: not a DINOv2 ViT-S/14 reg4 checkpoint: {detail}") from err
