"""Original-format checkpoints (Meta DINOv2 .pth, OpenAI TorchScript .pt, SAM 2.1 .pt), made here from
random weights in the original key layout, load through --weights DIR and reproduce the model."""

from __future__ import annotations

import pytest
import torch

from otas_logs.errors import ModelLoadError
from otas_logs.models.catalog import CATALOG
from otas_logs.models.weights import WeightsSource, seeded
from tests.models._checkpoints import meta_dinov2_state, openai_clip_state, torchscript_archive


def test_meta_dinov2_checkpoint_loads_and_matches(tmp_path, cpu):
    import timm

    from otas_logs.models.dino import Dinov2Encoder, build_dinov2

    with seeded(11):
        original = timm.create_model("vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0)
        cls_pos = torch.randn(1, 1, 384) * 0.02
    torch.save(meta_dinov2_state(original, cls_pos), tmp_path / "dinov2_vits14_reg4_pretrain.pth")

    loaded = build_dinov2(
        CATALOG["dinov2_vits14_reg4"], WeightsSource("dir", tmp_path), cpu, input_size_px=224
    )
    reference = Dinov2Encoder(original, cpu, input_size_px=224, model_id="in-memory")
    images = torch.rand(2, 3, 120, 160)
    assert torch.allclose(loaded.encode(images), reference.encode(images), atol=1e-5)


def test_openai_torchscript_clip_checkpoint_loads_and_matches(tmp_path, cpu):
    import open_clip

    from otas_logs.models.clip import ClipEncoder, build_clip

    with seeded(12):
        original = open_clip.create_model("ViT-B-16", pretrained=None, force_quick_gelu=True)
    # OpenAI ships fp16 weights plus three hyper-parameter entries in a TorchScript archive.
    torchscript_archive(openai_clip_state(original), tmp_path / "ViT-B-16.pt")
    with torch.no_grad():
        for p in original.parameters():
            p.copy_(p.half().float())  # the same rounding the archive went through

    source = WeightsSource("dir", tmp_path)
    loaded = build_clip(CATALOG["clip_vitb16_openai"], source, cpu, short_side_px=224, normalization="clip")
    reference = ClipEncoder(original, cpu, short_side_px=224, normalization="clip", model_id="in-memory")
    images = torch.rand(1, 3, 120, 160)
    assert torch.allclose(loaded.encode_dense(images), reference.encode_dense(images), atol=1e-4)
    assert torch.allclose(loaded.encode_text(["road"]), reference.encode_text(["road"]), atol=1e-5)


def test_sam2_checkpoint_loads_from_a_folder(tmp_path, cpu, sam_tiny):
    from otas_logs.models.sam2_refiner import build_sam2_refiner

    torch.save({"model": sam_tiny.model.state_dict()}, tmp_path / "sam2.1_hiera_tiny.pt")
    loaded = build_sam2_refiner(CATALOG["sam2.1_hiera_t"], WeightsSource("dir", tmp_path), cpu)
    images = torch.rand(1, 3, 96, 128)
    a, b = loaded.embed(images), sam_tiny.embed(images)
    assert torch.allclose(a.image_embed, b.image_embed, atol=1e-5)


def test_a_missing_checkpoint_names_the_file_and_both_remedies(tmp_path, cpu):
    from otas_logs.models.dino import build_dinov2

    with pytest.raises(ModelLoadError) as info:
        build_dinov2(CATALOG["dinov2_vits14_reg4"], WeightsSource("dir", tmp_path), cpu, input_size_px=224)
    message = str(info.value)
    assert "dinov2_vits14_reg4_pretrain.pth" in message
    assert "weights fetch" in message and "--weights random" in message


def test_a_wrong_checkpoint_is_a_clear_error(tmp_path, cpu):
    from otas_logs.models.dino import build_dinov2

    torch.save({"something": torch.zeros(3)}, tmp_path / "dinov2_vits14_reg4_pretrain.pth")
    with pytest.raises(ModelLoadError, match="not a DINOv2"):
        build_dinov2(CATALOG["dinov2_vits14_reg4"], WeightsSource("dir", tmp_path), cpu, input_size_px=224)


def test_provenance_hashes_the_checkpoint_files_used(tmp_path, cpu, random_encoders):
    import dataclasses
    import hashlib

    (tmp_path / "dinov2_vits14_reg4_pretrain.pth").write_bytes(b"a")
    (tmp_path / "ViT-B-16.pt").write_bytes(b"b")
    encoders = dataclasses.replace(
        random_encoders,
        weights=WeightsSource("dir", tmp_path),
        model_names=("dinov2_vits14_reg4", "clip_vitb16_openai"),
    )
    files = encoders.provenance()["weights_files"]
    assert files == {
        "dinov2_vits14_reg4_pretrain.pth": hashlib.sha256(b"a").hexdigest(),
        "ViT-B-16.pt": hashlib.sha256(b"b").hexdigest(),
    }
    assert random_encoders.provenance()["weights_files"] is None
