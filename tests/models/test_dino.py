"""DINOv2 patch tokens: prefix tokens dropped, the reference's positional-embedding rule (and Meta's
hub rule as an option), shapes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from otas_logs.models.pos_embed import EXACT_RULE, OFFSET_RULE, pos_embed_rule, resize_grid_pos_embed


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


def test_the_paper_presets_resize_with_the_offset_rule(random_encoders):
    assert random_encoders.vision.pos_rule == OFFSET_RULE
    assert OFFSET_RULE.offset == 0.1 and not OFFSET_RULE.antialias
    assert pos_embed_rule("exact") == EXACT_RULE and EXACT_RULE.antialias


def _bicubic_at(values, coordinate):
    """PyTorch's bicubic (A = -0.75, borders clamped) of 1-D ``values`` at a source coordinate."""
    a = -0.75
    base = int(np.floor(coordinate))
    t = coordinate - base

    def near(x):
        return ((a + 2) * x - (a + 3)) * x * x + 1

    def far(x):
        return ((a * x - 5 * a) * x + 8 * a) * x - 4 * a

    weights = (far(t + 1), near(t), near(1 - t), far(2 - t))
    taps = [values[min(max(base - 1 + k, 0), len(values) - 1)] for k in range(4)]
    return sum(w * v for w, v in zip(weights, taps, strict=True))


def test_the_offset_rule_samples_where_the_reference_does():
    """Output cell i of the offset rule reads the source coordinate (i + 0.5) * 37 / 16.1 - 0.5
    (DINOv2's interpolate_offset 0.1: scale_factor (16 + 0.1) / 37), bicubic, no antialiasing."""
    rng = np.random.default_rng(0)
    column = rng.normal(size=37)
    pos = torch.from_numpy(np.repeat(column[:, None], 37, axis=1).reshape(37 * 37, 1)).float()
    offset = resize_grid_pos_embed(pos, 16, 16, OFFSET_RULE).reshape(16, 16)
    exact = resize_grid_pos_embed(pos, 16, 16, EXACT_RULE).reshape(16, 16)
    for i in range(16):
        expected = _bicubic_at(column, (i + 0.5) * 37 / 16.1 - 0.5)
        assert offset[i, 5].item() == pytest.approx(expected, abs=1e-5)
    assert (offset - exact).abs().max() > 0.05  # the hub rule samples elsewhere, and antialiased


def test_tokens_at_224_follow_the_offset_rule(random_encoders):
    """Our forward with the offset rule equals timm's own blocks fed the positional embedding
    resized as DINOv2's vendored code does (bicubic, scale_factor (16 + 0.1) / 37, no antialias)."""
    dino = random_encoders.vision
    m = dino.model
    torch.manual_seed(4)
    x = torch.randn(2, 3, 224, 224)
    grid = m.pos_embed[0].reshape(1, 37, 37, 384).permute(0, 3, 1, 2)
    pos = F.interpolate(grid, scale_factor=(16.1 / 37, 16.1 / 37), mode="bicubic", align_corners=False)
    with torch.inference_mode():
        tokens = m.patch_embed.norm(m.patch_embed.proj(x).flatten(2).transpose(1, 2))
        tokens = tokens + pos.permute(0, 2, 3, 1).reshape(1, 256, 384)
        prefix = torch.cat([m.cls_token.expand(2, -1, -1), m.reg_token.expand(2, -1, -1)], dim=1)
        expected = m.norm(m.blocks(m.norm_pre(torch.cat([prefix, tokens], dim=1))))[:, 5:]
        ours = dino.forward_tokens(x)
    assert torch.allclose(ours.reshape(2, -1, 384), expected, atol=1e-5)


def test_tokens_at_224_with_the_exact_rule_equal_timms_dynamic_size_model(random_encoders, cpu):
    """The ``exact`` option: DINOv2 with registers as Meta's hub builds it (interpolate_offset=0,
    interpolate_antialias=True) resizes to the exact grid, antialiased, as timm's dynamic-size
    model does, so the two agree on a 16 x 16 grid."""
    import timm

    from otas_logs.models.dino import Dinov2Encoder

    model = random_encoders.vision.model
    dino = Dinov2Encoder(model, cpu, input_size_px=224, model_id="x", pos_rule=EXACT_RULE)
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

    reg = resize_grid_pos_embed(pos, 16, 16, EXACT_RULE)
    expected = F.interpolate(grid, size=(16, 16), mode="bicubic", align_corners=False, antialias=True)
    assert torch.allclose(reg, flat(expected), atol=1e-6)
    assert torch.allclose(
        reg, resample_abs_pos_embed(pos[None], new_size=(16, 16), num_prefix_tokens=0)[0], atol=1e-5
    )
    offset = resize_grid_pos_embed(pos, 16, 20, OFFSET_RULE)
    expected = F.interpolate(grid, scale_factor=(16.1 / 37, 20.1 / 37), mode="bicubic", align_corners=False)
    assert torch.allclose(offset, flat(expected), atol=1e-6)
    assert (
        resize_grid_pos_embed(pos, 16, 16, OFFSET_RULE) - reg
    ).abs().max() > 0.05  # the rules differ visibly


def test_positional_embedding_resize_is_identity_at_the_training_grid_and_checks_shape():
    from otas_logs.errors import ShapeError

    pos = torch.randn(14 * 14, 8)
    assert resize_grid_pos_embed(pos, 14, 14) is pos
    assert resize_grid_pos_embed(pos, 14, 20).shape == (280, 8)
    # MaskCLIP resamples even at 14 x 14 when the input was not square (scale (14 + 0.1) / 14)
    resampled = resize_grid_pos_embed(pos, 14, 14, square_input=False)
    assert resampled.shape == (196, 8) and not torch.equal(resampled, pos)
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
