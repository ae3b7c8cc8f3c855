"""Every model a preset can name: library ids, hub ids, original checkpoint files and their URLs."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CATALOG", "ModelSpec", "models_for"]


@dataclass(frozen=True)
class ModelSpec:
    name: str  # the id presets use
    library: str  # "timm", "open_clip" or "sam2"
    architecture: str  # timm model name, open_clip model name or sam2 config file
    hub_id: str  # what --weights hub loads
    hub_repo: str  # the Hugging Face repo holding the hub weights (for `weights check`)
    hub_files: tuple[str, ...]  # any of these in the repo's cache counts as present
    local_file: str  # the original-format checkpoint --weights DIR expects
    url: str  # where `weights fetch` downloads local_file from
    sha256_prefix: str = ""  # known digest prefix of local_file, checked after download


CATALOG: dict[str, ModelSpec] = {
    spec.name: spec
    for spec in (
        ModelSpec(
            name="dinov2_vits14_reg4",
            library="timm",
            architecture="vit_small_patch14_reg4_dinov2",
            hub_id="vit_small_patch14_reg4_dinov2.lvd142m",
            hub_repo="timm/vit_small_patch14_reg4_dinov2.lvd142m",
            hub_files=("model.safetensors", "pytorch_model.bin"),
            local_file="dinov2_vits14_reg4_pretrain.pth",
            url="https://dl.fbaipublicfiles.com/dinov2/dinov2_vits14/dinov2_vits14_reg4_pretrain.pth",
        ),
        ModelSpec(
            name="clip_vitb16_openai",
            library="open_clip",
            architecture="ViT-B-16",
            hub_id="openai",
            hub_repo="timm/vit_base_patch16_clip_224.openai",
            hub_files=("open_clip_model.safetensors", "open_clip_pytorch_model.bin"),
            local_file="ViT-B-16.pt",
            url="https://openaipublic.azureedge.net/clip/models/"
            "5806e77cd80f8b59890b7e101eabd078d9fb84e6937f9e85e4ecb61988df416f/ViT-B-16.pt",
            sha256_prefix="5806e77cd80f8b59890b7e101eabd078d9fb84e6937f9e85e4ecb61988df416f",
        ),
        ModelSpec(
            name="sam2.1_hiera_t",
            library="sam2",
            architecture="configs/sam2.1/sam2.1_hiera_t.yaml",
            hub_id="facebook/sam2.1-hiera-tiny",
            hub_repo="facebook/sam2.1-hiera-tiny",
            hub_files=("sam2.1_hiera_tiny.pt",),
            local_file="sam2.1_hiera_tiny.pt",
            url="https://dl.fbaipublicfiles.com/segment_anything_2/092824/sam2.1_hiera_tiny.pt",
        ),
        ModelSpec(
            name="sam2.1_hiera_l",
            library="sam2",
            architecture="configs/sam2.1/sam2.1_hiera_l.yaml",
            hub_id="facebook/sam2.1-hiera-large",
            hub_repo="facebook/sam2.1-hiera-large",
            hub_files=("sam2.1_hiera_large.pt",),
            local_file="sam2.1_hiera_large.pt",
            url="https://dl.fbaipublicfiles.com/segment_anything_2/092824/sam2.1_hiera_large.pt",
        ),
    )
}


def models_for(vision: str, language: str, refiner: str) -> list[ModelSpec]:
    """The specs a preset's encoders and refiner need, in load order."""
    names = [vision, language] + ([] if refiner == "none" else [refiner])
    return [CATALOG[n] for n in names]
