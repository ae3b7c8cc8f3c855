"""The encoders' rewritten blocks give the modules' own outputs bit for bit, in fp32 and under autocast."""

from __future__ import annotations

import open_clip
import pytest
import timm
import torch
from torch import nn

from otas_logs.errors import ShapeError
from otas_logs.models.vit_blocks import clip_block, dinov2_block, is_plain_clip_block, is_plain_dinov2_block


@pytest.fixture(scope="module")
def clip_blocks() -> list[nn.Module]:
    torch.manual_seed(0)
    model = open_clip.create_model("ViT-B-16", pretrained=None, force_quick_gelu=True).eval()
    blocks = list(model.visual.transformer.resblocks[:2])
    with torch.no_grad():  # open_clip initialises biases to zero: give them values to add
        for p in (b.attn.in_proj_bias for b in blocks):
            p.normal_(0.0, 0.1)
    return blocks


@pytest.fixture(scope="module")
def dino_blocks() -> list[nn.Module]:
    torch.manual_seed(0)
    model = timm.create_model("vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0).eval()
    blocks = list(model.blocks[:2])
    with torch.no_grad():  # DINOv2's layer scale starts at 1e-5: make it matter
        for b in blocks:
            b.ls1.gamma.uniform_(0.5, 1.5)
            b.ls2.gamma.uniform_(0.5, 1.5)
    return blocks


def test_the_catalog_blocks_take_the_rewritten_path(clip_blocks, dino_blocks) -> None:
    assert all(is_plain_clip_block(b) for b in clip_blocks)
    assert all(is_plain_dinov2_block(b) for b in dino_blocks)
    assert not is_plain_clip_block(dino_blocks[0])
    assert not is_plain_dinov2_block(clip_blocks[0])


@pytest.mark.parametrize("length", [197, 337])
def test_clip_block_equals_the_module_bit_for_bit(clip_blocks, length) -> None:
    x = torch.randn(3, length, 768, generator=torch.Generator().manual_seed(length))
    with torch.inference_mode():
        for block in clip_blocks:
            expected = block(x)
            got = clip_block(x, block)
            assert torch.equal(got, expected)
            x = expected


def test_dinov2_block_equals_the_module_bit_for_bit(dino_blocks) -> None:
    x = torch.randn(2, 261, 384, generator=torch.Generator().manual_seed(1))
    before = x.clone()
    with torch.inference_mode():
        for block in dino_blocks:
            expected = block(x)
            assert torch.equal(dinov2_block(x, block), expected)
            x = expected
    assert not torch.equal(x, before)


def test_the_input_tokens_are_not_modified(clip_blocks, dino_blocks) -> None:
    x = torch.randn(2, 50, 768, generator=torch.Generator().manual_seed(2))
    y = torch.randn(2, 50, 384, generator=torch.Generator().manual_seed(3))
    kept_x, kept_y = x.clone(), y.clone()
    with torch.inference_mode():
        clip_block(x, clip_blocks[0])
        dinov2_block(y, dino_blocks[0])
    assert torch.equal(x, kept_x) and torch.equal(y, kept_y)


def test_under_bf16_autocast_the_residual_stream_keeps_the_modules_dtype(clip_blocks, dino_blocks) -> None:
    x = torch.randn(2, 50, 768, generator=torch.Generator().manual_seed(4))
    y = torch.randn(2, 50, 384, generator=torch.Generator().manual_seed(5))
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        for block, fast, tokens in ((clip_blocks[0], clip_block, x), (dino_blocks[0], dinov2_block, y)):
            expected = block(tokens)
            got = fast(tokens, block)
            assert got.dtype == expected.dtype
            assert torch.equal(got, expected)


def test_a_block_of_another_shape_runs_as_the_module(dino_blocks) -> None:
    block = dino_blocks[0]
    gated = timm.create_model("vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0).blocks[0]
    gated.mlp.norm = nn.LayerNorm(1536)  # not the DINOv2 shape any more
    assert is_plain_dinov2_block(block) and not is_plain_dinov2_block(gated)
    x = torch.randn(1, 10, 384)
    with torch.inference_mode():
        assert torch.equal(dinov2_block(x, gated.eval()), gated(x))


def test_tokens_of_the_wrong_width_are_a_shape_error(clip_blocks) -> None:
    with pytest.raises(ShapeError, match="tokens"), torch.inference_mode():
        clip_block(torch.zeros(1, 10, 384), clip_blocks[0])


def test_training_blocks_and_manual_attention_are_left_to_the_module(clip_blocks, dino_blocks) -> None:
    clip, dinov2 = clip_blocks[0], dino_blocks[0]
    try:
        clip.train()
        dinov2.train()
        assert not is_plain_clip_block(clip) and not is_plain_dinov2_block(dinov2)
    finally:
        clip.eval()
        dinov2.eval()
    clip.attn.use_sdpa = False  # open_clip's softmax path: other bits than SDPA
    try:
        assert not is_plain_clip_block(clip)
        x = torch.randn(1, 10, 768)
        with torch.inference_mode():
            assert torch.equal(clip_block(x, clip), clip(x))
    finally:
        clip.attn.use_sdpa = True
    assert is_plain_clip_block(clip)
