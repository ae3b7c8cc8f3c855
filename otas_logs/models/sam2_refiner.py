"""SAM 2.1 mask refinement through the ``sam2`` package, prompted with a mask only.

Each frame's image is encoded once; every class mask of that frame is decoded against the same
embedding in one batched decoder call. As in the reference: the coarse mask is binarised, resized to
SAM's 256x256 mask-prompt grid and mapped to +-``mask_logit`` logits; of SAM's three outputs the one
with the highest predicted IoU is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from otas_logs.errors import ModelLoadError, ShapeError
from otas_logs.models.catalog import ModelSpec
from otas_logs.models.preprocess import IMAGENET_MEAN, IMAGENET_STD, check_image_batch, normalize, resize
from otas_logs.models.runtime import Runtime
from otas_logs.models.weights import WeightsSource, from_hub, local_checkpoint, seeded

__all__ = ["Sam2Embedding", "Sam2Refiner", "build_sam2_refiner"]


@dataclass(frozen=True)
class Sam2Embedding:
    image_embed: torch.Tensor  # (B, 256, S/16, S/16)
    high_res: tuple[torch.Tensor, ...]  # (B, 32, S/4, S/4), (B, 64, S/8, S/8)
    image_hw: tuple[int, int]


class Sam2Refiner:
    def __init__(
        self, model: torch.nn.Module, runtime: Runtime, *, model_id: str, mask_logit: float = 10.0
    ) -> None:
        self.model = model.to(runtime.device).eval()
        self.runtime = runtime
        self.model_id = model_id
        self.mask_logit = mask_logit
        self.image_size = int(model.image_size)
        self.mask_size = self.image_size // 4

    def embed(self, images: torch.Tensor) -> Sam2Embedding:
        check_image_batch(images)
        x = normalize(resize(images, self.image_size, self.image_size), IMAGENET_MEAN, IMAGENET_STD)
        m = self.model
        with self.runtime.inference():
            backbone = m.forward_image(x)
            _, feats, _, sizes = m._prepare_backbone_features(backbone)
            if m.directly_add_no_mem_embed:
                feats[-1] = feats[-1] + m.no_mem_embed
        batch = x.shape[0]
        maps = [f.permute(1, 2, 0).reshape(batch, -1, *size) for f, size in zip(feats, sizes, strict=True)]
        return Sam2Embedding(
            image_embed=maps[-1], high_res=tuple(maps[:-1]), image_hw=tuple(images.shape[-2:])
        )

    def refine(self, embedding: object, frame: int, masks: torch.Tensor) -> torch.Tensor:
        if not isinstance(embedding, Sam2Embedding):
            raise TypeError("embedding must come from Sam2Refiner.embed")
        if masks.ndim != 3 or tuple(masks.shape[1:]) != embedding.image_hw:
            raise ShapeError(
                "masks", f"(M, {embedding.image_hw[0]}, {embedding.image_hw[1]})", tuple(masks.shape)
            )
        out = torch.zeros_like(masks, dtype=torch.bool)
        nonempty = masks.flatten(1).any(dim=1)
        if not bool(nonempty.any()):
            return out  # nothing to refine: SAM would only hallucinate from an all-negative prompt
        prompt = F.interpolate(masks[nonempty, None].float(), size=(self.mask_size,) * 2, mode="bilinear")
        logits_in = torch.where(prompt > 0.5, self.mask_logit, -self.mask_logit)
        m = self.model
        with self.runtime.inference():
            sparse, dense = m.sam_prompt_encoder(points=None, boxes=None, masks=logits_in)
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
        full = F.interpolate(
            best[:, None].float(), size=embedding.image_hw, mode="bilinear", align_corners=False
        )
        out[nonempty] = full[:, 0] > 0.0
        return out


def build_sam2_refiner(
    spec: ModelSpec, source: WeightsSource, runtime: Runtime, *, mask_logit: float
) -> Sam2Refiner:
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
    return Sam2Refiner(model, runtime, model_id=f"sam2/{spec.hub_id}", mask_logit=mask_logit)
