"""SAM 2.1 mask refinement through the ``sam2`` package, prompted with a mask only.

Each frame's image is encoded once (resized as ``SAM2ImagePredictor`` does: bilinear, antialiased,
in float); every mask prompt of that frame is decoded against the same embedding in one batched
decoder call, and of SAM's three outputs the one with the highest predicted IoU is kept. The
prompts arrive as logits on SAM's 256x256 mask-prompt grid (``stages.refine.prompt_logits``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from otas_logs.errors import ModelLoadError, ShapeError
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
from otas_logs.models.weights import WeightsSource, from_hub, local_checkpoint, seeded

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
    from sam2.build_sam import build_sam2, build_sam2_hf  # noqa: PLC0415

    device = str(runtime.device)
    if source.kind == "hub":
        model = from_hub(spec, source, lambda: build_sam2_hf(spec.hub_id, device=device))
    else:
        checkpoint = str(local_checkpoint(spec, source)) if source.kind == "dir" else None
        try:
            with seeded(source.seed):  # only random initialisation draws from it
                model = build_sam2(spec.architecture, checkpoint, device=device)
        except Exception as err:  # hydra and checkpoint failures come in many types
            what = f"{spec.name}: cannot build SAM 2.1 from {source.describe()}"
            raise ModelLoadError(f"{what}: {err}") from err
    return Sam2Refiner(model, runtime, model_id=f"sam2/{spec.hub_id}")
