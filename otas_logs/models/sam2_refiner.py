"""SAM 2.1 mask refinement through the ``sam2`` package, prompted with a mask only.

Each frame's image is encoded once (resized as ``SAM2ImagePredictor`` does: bilinear, antialiased,
in float); every mask prompt of that frame is decoded against the same embedding in one batched
decoder call, and of SAM's three outputs the one with the highest predicted IoU is kept. The
prompts arrive as logits on SAM's 256x256 mask-prompt grid (``stages.refine.prompt_logits``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from otas_logs.errors import ModelLoadError, ShapeError, one_line
from otas_logs.models.catalog import ModelSpec
from otas_logs.models.preprocess import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    check_image_batch,
    normalize,
    resize_float,
    unit_float,
)
from otas_logs.models.runtime import Runtime
from otas_logs.models.weights import WeightsSource, from_hub, local_checkpoint, read_checkpoint, seeded

if TYPE_CHECKING:
    from sam2.modeling.sam2_base import SAM2Base  # sam2 ships no type information: Any to mypy

__all__ = ["Sam2Embedding", "Sam2Refiner", "build_sam2_refiner", "image_features"]


@dataclass(frozen=True)
class Sam2Embedding:
    image_embed: torch.Tensor  # (B, 256, S/16, S/16)
    high_res: tuple[torch.Tensor, ...]  # (B, 32, S/4, S/4), (B, 64, S/8, S/8)
    image_hw: tuple[int, int]


class Sam2Refiner:
    accepts_uint8 = True  # embed converts to float itself (protocols)

    def __init__(self, model: SAM2Base, runtime: Runtime, *, model_id: str) -> None:
        self.model = model.to(runtime.device).eval()
        self.runtime = runtime
        self.model_id = model_id
        self.image_size = int(model.image_size)
        self.prompt_size = self.image_size // 4  # the mask prompt's grid (256 for 1024 px)

    def embed(self, images: torch.Tensor) -> Sam2Embedding:
        check_image_batch(images)
        resized = resize_float(unit_float(images), self.image_size, self.image_size)
        x = normalize(resized, IMAGENET_MEAN, IMAGENET_STD)
        m = self.model
        with self.runtime.inference():
            levels = image_features(m, x)[-m.num_feature_levels :]
            # as SAM2Base._prepare_backbone_features and SAM2ImagePredictor.set_image: (HW, B, C)
            feats = [f.flatten(2).permute(2, 0, 1) for f in levels]
            if m.directly_add_no_mem_embed:
                feats[-1] = feats[-1] + m.no_mem_embed
        batch = x.shape[0]
        sizes = [tuple(f.shape[-2:]) for f in levels]
        maps = [f.permute(1, 2, 0).reshape(batch, -1, *size) for f, size in zip(feats, sizes, strict=True)]
        height, width = images.shape[-2:]
        return Sam2Embedding(image_embed=maps[-1], high_res=tuple(maps[:-1]), image_hw=(height, width))

    def refine(self, embedding: object, frame: int, logits: torch.Tensor) -> torch.Tensor:
        """(M, s, s) mask-prompt logits of frame ``frame`` -> (M, H, W) bool refined masks."""
        if not isinstance(embedding, Sam2Embedding):
            raise TypeError("embedding must come from Sam2Refiner.embed")
        size = self.prompt_size
        if logits.ndim != 3 or tuple(logits.shape[1:]) != (size, size):
            raise ShapeError("mask-prompt logits", f"(M, {size}, {size})", tuple(logits.shape))
        height, width = embedding.image_hw
        if logits.shape[0] == 0:
            return torch.zeros(0, height, width, dtype=torch.bool, device=logits.device)
        m = self.model
        with self.runtime.inference():
            sparse, dense = m.sam_prompt_encoder(points=None, boxes=None, masks=logits[:, None].float())
            low_res, iou, _, _ = m.sam_mask_decoder(
                image_embeddings=embedding.image_embed[frame : frame + 1],
                image_pe=m.sam_prompt_encoder.get_dense_pe(),
                sparse_prompt_embeddings=sparse,
                dense_prompt_embeddings=dense,
                multimask_output=True,
                repeat_image=True,
                high_res_features=[f[frame : frame + 1] for f in embedding.high_res],
            )
        best = low_res[torch.arange(low_res.shape[0], device=low_res.device), iou.argmax(dim=1)]
        full = F.interpolate(best[:, None].float(), (height, width), mode="bilinear", align_corners=False)
        return full[:, 0] > 0.0  # as SAM2ImagePredictor: bilinear to the image, logits above 0


def image_features(model: SAM2Base, x: torch.Tensor) -> list[torch.Tensor]:
    """``SAM2Base.forward_image(x)["backbone_fpn"]``, bit for bit, without the positional encodings.

    The FPN neck also returns a sine encoding per level, copied out of its cache for every image
    (about 90 MB per 1024 px frame, 0.1 s of the 1.6 s image encoder on the 2-core CPU); only the
    video memory attention reads them, never the mask decoder. Necks other than the released
    configs' (sum fusion, nearest top-down) go through ``forward_image`` itself.
    """
    encoder = model.image_encoder
    neck = encoder.neck
    if type(neck).__name__ != "FpnNeck" or neck.fuse_type != "sum" or neck.fpn_interp_model != "nearest":
        return list(model.forward_image(x)["backbone_fpn"])
    levels = encoder.trunk(x)  # high to low resolution
    last = len(neck.convs) - 1
    out: list[torch.Tensor] = [x] * len(levels)
    previous: torch.Tensor | None = None
    for i in range(last, -1, -1):  # top-down, from the coarsest level
        lateral = neck.convs[last - i](levels[i])
        if i in neck.fpn_top_down_levels and previous is not None:
            top_down = F.interpolate(previous.to(torch.float32), scale_factor=2.0, mode="nearest")
            previous = lateral + top_down
        else:
            previous = lateral
        out[i] = previous
    features = out[: -encoder.scalp] if encoder.scalp > 0 else out
    if model.use_high_res_features_in_sam:  # forward_image precomputes the decoder's projections
        features[0] = model.sam_mask_decoder.conv_s0(features[0])
        features[1] = model.sam_mask_decoder.conv_s1(features[1])
    return features


def build_sam2_refiner(spec: ModelSpec, source: WeightsSource, runtime: Runtime) -> Sam2Refiner:
    """SAM 2.1 from the hub's or a folder's ``.pt`` checkpoint (a pickled state dict, read here with
    ``weights_only=True`` whatever the ``sam2`` version does), or seeded random weights."""
    device = str(runtime.device)
    if source.kind == "hub":

        def from_cache() -> SAM2Base:
            from huggingface_hub import hf_hub_download  # noqa: PLC0415

            return _build(spec, Path(hf_hub_download(spec.hub_repo, spec.hub_files[0])), device, 0)

        model = from_hub(spec, source, from_cache)
    else:
        checkpoint = local_checkpoint(spec, source) if source.kind == "dir" else None
        model = _build(spec, checkpoint, device, source.seed)
    return Sam2Refiner(model, runtime, model_id=f"sam2/{spec.hub_id}")


def _build(spec: ModelSpec, checkpoint: Path | None, device: str, seed: int) -> SAM2Base:
    """The checkpoint's state dict (read first: a bad file fails before the build), the architecture
    from sam2's config (random init from ``seed``), then the weights, strictly."""
    from sam2.build_sam import build_sam2  # noqa: PLC0415

    state = None if checkpoint is None else _read_state(checkpoint)
    try:
        with seeded(seed):  # only random initialisation draws from it
            model = build_sam2(spec.architecture, None, device=device)
    except Exception as err:  # hydra failures come in many types
        what = f"{spec.name}: cannot build SAM 2.1 ({spec.architecture})"
        raise ModelLoadError(f"{what}: {one_line(err)[:300]}") from err
    if state is not None:
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as err:
            detail = one_line(err)[:300]
            raise ModelLoadError(f"{checkpoint}: weights do not fit {spec.name}: {detail}") from err
    return model


def _read_state(path: Path) -> dict[str, torch.Tensor]:
    """Meta's checkpoint: ``{"model": state dict}``, unpickled with ``weights_only=True``."""
    state = read_checkpoint(path)
    if not isinstance(state, dict) or not isinstance(state.get("model"), dict):
        raise ModelLoadError(f"{path}: not a SAM 2.1 checkpoint (no 'model' state dict)")
    return state["model"]
