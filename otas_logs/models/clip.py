"""CLIP ViT-B/16 through open_clip: MaskCLIP dense features and cached text embeddings.

Dense features (MaskCLIP): all blocks but the last run normally; the last applies only ln_1, the
value third of the fused in-projection and the attention output projection (no attention mixing,
no residual, no MLP). CLS is dropped, then ln_post and the visual projection give 512-d vectors.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from otas_logs.config.preset import ClipGrid, ClipNormalization, ClipWeights, ResizeKernel
from otas_logs.errors import ModelLoadError, one_line
from otas_logs.models.catalog import ModelSpec
from otas_logs.models.pos_embed import resize_grid_pos_embed
from otas_logs.models.preprocess import (
    CLIP_MEAN,
    CLIP_STD,
    IMAGENET_MEAN,
    IMAGENET_STD,
    check_image_batch,
    normalize,
    resize,
    short_side_size,
)
from otas_logs.models.runtime import Runtime
from otas_logs.models.torchscript import is_torchscript_archive, read_torchscript_tensors
from otas_logs.models.vit_blocks import clip_block
from otas_logs.models.weights import WeightsSource, from_hub, local_checkpoint, read_checkpoint, seeded

if TYPE_CHECKING:
    from open_clip import CLIP  # open_clip ships no type information: Any to mypy

__all__ = ["ClipEncoder", "build_clip", "read_openai_checkpoint"]

# Entries OpenAI's archive carries that are hyper-parameters, not weights.
_OPENAI_EXTRA_KEYS = ("input_resolution", "context_length", "vocab_size")

# Prompts per pass of the text transformer: its activations grow with the batch (tens of MB a
# prompt), so a thousand prompts in one pass took 4 GB; batches keep the peak to a few hundred MB.
TEXT_BATCH = 64


class ClipEncoder:
    """Dense language tokens for images and L2-normalised text embeddings, cached by prompt."""

    accepts_uint8 = True  # the 8-bit resize reads the frames' bytes (protocols)

    def __init__(
        self,
        model: CLIP,
        runtime: Runtime,
        *,
        short_side_px: int,
        normalization: ClipNormalization,
        model_id: str,
        grid_rule: ClipGrid = "floor",
        resize_kernel: ResizeKernel = "bilinear",
    ) -> None:
        import open_clip  # noqa: PLC0415

        self.model = model.to(runtime.device).eval()
        # "fp16" where the model was converted by to_openai_fp16 (encoders.clip_weights)
        self.weights: ClipWeights = "fp16" if model.visual.conv1.weight.dtype == torch.float16 else "fp32"
        self.runtime = runtime
        self.short_side_px = short_side_px
        self.normalization = normalization
        self.model_id = model_id
        self.grid_rule = grid_rule
        self.resize_kernel = resize_kernel
        self.embed_dim = int(model.visual.output_dim)
        self.patch_px = int(model.visual.conv1.kernel_size[0])
        self._tokenizer = open_clip.get_tokenizer("ViT-B-16")
        self._text_cache: dict[str, torch.Tensor] = {}

    def input_size(self, height: int, width: int) -> tuple[int, int]:
        """(height, width) in pixels CLIP sees of a ``height`` x ``width`` frame."""
        return short_side_size(height, width, self.short_side_px, self.patch_px, self.grid_rule)

    def grid_size(self, height: int, width: int) -> tuple[int, int]:
        h_px, w_px = self.input_size(height, width)
        return h_px // self.patch_px, w_px // self.patch_px  # the patch convolution drops the rest

    def encode_dense(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB, uint8 levels or float in [0, 1] -> (B, h, w, 512) float32 MaskCLIP
        features (not normalised)."""
        check_image_batch(images)
        h_px, w_px = self.input_size(images.shape[2], images.shape[3])
        mean, std = (CLIP_MEAN, CLIP_STD) if self.normalization == "clip" else (IMAGENET_MEAN, IMAGENET_STD)
        x = normalize(resize(images, h_px, w_px, self.resize_kernel), mean, std)
        x = x.to(self.model.visual.conv1.weight.dtype)  # as OpenAI's image.type(self.dtype)
        with self.runtime.inference():
            dense = self.forward_dense(x)
        return dense.float()

    def forward_dense(self, x: torch.Tensor) -> torch.Tensor:
        v = self.model.visual
        patches = v.conv1(x)  # (B, width, h, w)
        batch, width, h, w = patches.shape
        tokens = patches.flatten(2).transpose(1, 2)
        pos = v.positional_embedding  # resized in fp32, then cast (bf16 only rounds once)
        if v.class_embedding.dtype == torch.float16:  # OpenAI's fp16 model adds the two in fp16
            cls = (v.class_embedding + pos[0].half()).expand(batch, 1, width)
        else:
            cls = (v.class_embedding + pos[0]).to(tokens.dtype).expand(batch, 1, width)
        square = x.shape[2] == x.shape[3]
        tokens = tokens + resize_grid_pos_embed(pos[1:], h, w, square_input=square).to(tokens.dtype)
        seq = v.ln_pre(torch.cat([cls, tokens], dim=1))
        for block in v.transformer.resblocks[:-1]:
            seq = clip_block(seq, block)
        last = v.transformer.resblocks[-1]
        value_w = last.attn.in_proj_weight[2 * width :]
        value_b = last.attn.in_proj_bias[2 * width :]
        seq = last.attn.out_proj(F.linear(last.ln_1(seq), value_w, value_b))
        dense = v.ln_post(seq[:, 1:]) @ v.proj
        return dense.reshape(batch, h, w, -1)

    def encode_text(self, prompts: Sequence[str]) -> torch.Tensor:
        """(P, 512) float32 L2-normalised embeddings; each distinct prompt is encoded once, in
        batches of at most ``TEXT_BATCH``."""
        missing = [p for p in dict.fromkeys(prompts) if p not in self._text_cache]
        for start in range(0, len(missing), TEXT_BATCH):
            batch = missing[start : start + TEXT_BATCH]
            tokens = self._tokenizer(batch).to(self.runtime.device)
            with self.runtime.inference():
                embedded = self.model.encode_text(tokens)
            self._text_cache.update(zip(batch, F.normalize(embedded.float(), dim=-1), strict=True))
        if not prompts:
            return torch.zeros(0, self.embed_dim, device=self.runtime.device)
        return torch.stack([self._text_cache[p] for p in prompts])

    @property
    def cached_prompts(self) -> int:
        return len(self._text_cache)


def build_clip(
    spec: ModelSpec,
    source: WeightsSource,
    runtime: Runtime,
    *,
    short_side_px: int,
    normalization: ClipNormalization,
    grid_rule: ClipGrid = "floor",
    resize_kernel: ResizeKernel = "bilinear",
    weights: ClipWeights = "fp32",
) -> ClipEncoder:
    import open_clip  # noqa: PLC0415

    if source.kind == "hub":
        model = from_hub(
            spec,
            source,
            lambda: open_clip.create_model(spec.architecture, pretrained=spec.hub_id, force_quick_gelu=True),
        )
    else:
        with seeded(source.seed), _quiet_open_clip():
            model = open_clip.create_model(spec.architecture, pretrained=None, force_quick_gelu=True)
        if source.kind == "dir":
            path = local_checkpoint(spec, source)
            try:
                model.load_state_dict(read_openai_checkpoint(path), strict=True)
            except RuntimeError as err:
                raise ModelLoadError(
                    f"{path}: weights do not fit open_clip ViT-B-16: {one_line(err)[:300]}"
                ) from err
    if weights == "fp16":
        to_openai_fp16(model)
    model_id = f"open_clip/{spec.architecture}/{spec.hub_id}"
    return ClipEncoder(
        model,
        runtime,
        short_side_px=short_side_px,
        normalization=normalization,
        model_id=model_id,
        grid_rule=grid_rule,
        resize_kernel=resize_kernel,
    )


def to_openai_fp16(model: torch.nn.Module) -> None:
    """In place: the parameters OpenAI's ``clip.load`` makes fp16 on CUDA (``convert_weights``):
    every convolution's and linear layer's weight and bias, the attention in-projections (weight
    and bias), and the ``proj``, ``text_projection`` and ``class_embedding`` parameters. LayerNorms,
    the embeddings and the positional embeddings stay fp32, so each LayerNorm computes in fp32 and
    returns fp16."""
    # open_clip's attention modules hold the fused in-projection as parameters of their own, as
    # torch's MultiheadAttention does
    named = ("in_proj_weight", "in_proj_bias", "proj", "text_projection", "class_embedding")
    for module in model.modules():
        if isinstance(module, torch.nn.Conv2d | torch.nn.Linear):
            module.half()
        for name in named:
            tensor = getattr(module, name, None)
            if isinstance(tensor, torch.nn.Parameter):
                tensor.data = tensor.data.half()


def read_openai_checkpoint(path: Path) -> dict[str, torch.Tensor]:
    """OpenAI's ``ViT-B-16.pt`` (a TorchScript archive) or a state dict saved with ``torch.save``,
    read without running code: the archive's tensors through :mod:`otas_logs.models.torchscript`
    (``torch.jit.load`` would run its TorchScript), a state dict with ``weights_only=True``."""

    state = read_torchscript_tensors(path) if is_torchscript_archive(path) else read_checkpoint(path)
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ModelLoadError(f"{path}: not a CLIP state dict (names to tensors)")
    state = {k: v for k, v in state.items() if k not in _OPENAI_EXTRA_KEYS}
    return {str(k): v.float() for k, v in state.items()}  # the archive is fp16; compute in fp32


@contextlib.contextmanager
def _quiet_open_clip() -> Iterator[None]:
    """open_clip logs a warning for every random init; random weights are announced once by us."""
    log = logging.getLogger("open_clip.factory")
    previous = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(previous)
