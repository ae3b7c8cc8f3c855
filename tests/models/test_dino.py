"""DINOv2 patch tokens: prefix tokens dropped, DINOv2's positional-embedding rule, shapes."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from otas_logs.models.pos_embed import CLIP_RULE, DINOV2_REG_RULE, resize_grid_pos_embed


def test_tokens_equal_timm_at_the_training_grid(random_encoders):
    """At 518 px no resizing happens, so our forward must equal timm's own, minus cls + 4 registers."""
    dino = random_encoders.vision
    torch.manual_seed(2)
    x = torch.randn(1, 3, 518, 518)
    with torch.inference_mode():
        ours = dino.forward_tokens(x)
        timm_tokens = dino.model.forward_features(x)
    assert dino.model.num_prefix_tokens == 5
    assert ours.shape == (1, 37, 37, 384)
    assert torch.allclose(ours.reshape(1, -1, 384), timm_tokens[:, 5:], atol=1e-5)


def test_tokens_at_224_equal_timms_dynamic_size_model(random_encoders):
    """DINOv2 with registers resizes its positional embedding to the exact grid, antialiased (Meta's
    hub builds dinov2_vits14_reg with interpolate_offset=0, interpolate_antialias=True); timm's
    dynamic-size model does the same, so the two must agree on a 16 x 16 grid."""
    import timm

    dino = random_encoders.vision
    dynamic = timm.create_model(
        "vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0, dynamic_img_size=True
    )
    dynamic.load_state_dict(dino.model.state_dict())
    torch.manual_seed(4)
    x = torch.randn(2, 3, 224, 224)
    with torch.inference_mode():
        ours = dino.forward_tokens(x)
        reference = dynamic.eval().forward_features(x)[:, 5:]
    assert torch.allclose(ours.reshape(2, -1, 384), reference, atol=1e-5)


def test_the_two_positional_rules():
    from timm.layers import resample_abs_pos_embed

    torch.manual_seed(3)
    pos = torch.randn(37 * 37, 384)
    grid = pos.reshape(1, 37, 37, 384).permute(0, 3, 1, 2)

    def flat(t):
        return t.permute(0, 2, 3, 1).reshape(-1, 384)

    reg = resize_grid_pos_embed(pos, 16, 16, DINOV2_REG_RULE)
    expected = F.interpolate(grid, size=(16, 16), mode="bicubic", align_corners=False, antialias=True)
    assert torch.allclose(reg, flat(expected), atol=1e-6)
    assert torch.allclose(
        reg, resample_abs_pos_embed(pos[None], new_size=(16, 16), num_prefix_tokens=0)[0], atol=1e-5
    )
    offset = resize_grid_pos_embed(pos, 16, 20, CLIP_RULE)
    expected = F.interpolate(grid, scale_factor=(16.1 / 37, 20.1 / 37), mode="bicubic", align_corners=False)
    assert torch.allclose(offset, flat(expected), atol=1e-6)
    assert (
        resize_grid_pos_embed(pos, 16, 16, CLIP_RULE) - reg
    ).abs().max() > 0.05  # the rules differ visibly


def test_positional_embedding_resize_is_identity_at_the_training_grid_and_checks_shape():
    from otas_logs.errors import ShapeError

    pos = torch.randn(14 * 14, 8)
    assert resize_grid_pos_embed(pos, 14, 14) is pos
    assert resize_grid_pos_embed(pos, 14, 20).shape == (280, 8)
    with pytest.raises(ShapeError):
        resize_grid_pos_embed(torch.randn(15, 8), 3, 3)


def test_encode_squashes_any_frame_to_the_square_input(random_encoders):
    dino = random_encoders.vision
    for height, width in ((480, 640), (720, 1280), (120, 160)):
        out = dino.encode(torch.rand(2, 3, height, width))
        assert out.shape == (2, 16, 16, 384) and out.dtype == torch.float32
    assert dino.grid_size(720, 1280) == (16, 16)


def test_encoders_satisfy_the_protocols(random_encoders):
    from otas_logs.models.protocols import DenseLanguageEncoder, TextEncoder, VisionEncoder

    assert isinstance(random_encoders.vision, VisionEncoder)
    assert isinstance(random_encoders.language, DenseLanguageEncoder)
    assert isinstance(random_encoders.text, TextEncoder)


def test_bad_image_batches_are_refused(random_encoders):
    from otas_logs.errors import ShapeError

    with pytest.raises(ShapeError, match="images"):
        random_encoders.vision.encode(torch.rand(3, 64, 64))
