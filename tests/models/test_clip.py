"""MaskCLIP dense features against an independent computation from the same weights; text cache."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from otas_logs.models.preprocess import CLIP_MEAN, CLIP_STD, IMAGENET_MEAN, IMAGENET_STD


def _layer_norm(x, ln):
    mean = x.mean(-1, keepdim=True)
    var = ((x - mean) ** 2).mean(-1, keepdim=True)
    return (x - mean) / torch.sqrt(var + ln.eps) * ln.weight + ln.bias


def _attention(x, attn, heads):
    n, length, width = x.shape
    q, k, v = (x @ attn.in_proj_weight.T + attn.in_proj_bias).split(width, dim=-1)

    def split(t):
        return t.reshape(n, length, heads, width // heads).permute(0, 2, 1, 3)

    q, k, v = split(q), split(k), split(v)
    weights = torch.softmax(q @ k.transpose(-1, -2) / (width // heads) ** 0.5, dim=-1)
    mixed = (weights @ v).permute(0, 2, 1, 3).reshape(n, length, width)
    return mixed @ attn.out_proj.weight.T + attn.out_proj.bias


def _quick_gelu(x):
    return x * torch.sigmoid(1.702 * x)


def _reference_dense(visual, x):
    """MaskCLIP written out by hand: patchify, pos-embed rule, 11 full blocks, value path, projection."""
    width = visual.conv1.weight.shape[0]
    patch = visual.conv1.weight.shape[-1]
    n, _, height_px, width_px = x.shape
    h, w = height_px // patch, width_px // patch
    cols = x.reshape(n, 3, h, patch, w, patch).permute(0, 2, 4, 1, 3, 5).reshape(n, h * w, -1)
    tokens = cols @ visual.conv1.weight.reshape(width, -1).T
    pos = visual.positional_embedding
    grid = pos[1:].reshape(1, 14, 14, width).permute(0, 3, 1, 2)
    grid = F.interpolate(
        grid, scale_factor=((h + 0.1) / 14, (w + 0.1) / 14), mode="bicubic", align_corners=False
    )
    tokens = tokens + grid.permute(0, 2, 3, 1).reshape(h * w, width)
    seq = torch.cat([(visual.class_embedding + pos[0]).expand(n, 1, width), tokens], dim=1)
    seq = _layer_norm(seq, visual.ln_pre)
    blocks = list(visual.transformer.resblocks)
    heads = width // 64
    for block in blocks[:-1]:
        seq = seq + _attention(_layer_norm(seq, block.ln_1), block.attn, heads)
        hidden = _quick_gelu(_layer_norm(seq, block.ln_2) @ block.mlp.c_fc.weight.T + block.mlp.c_fc.bias)
        seq = seq + hidden @ block.mlp.c_proj.weight.T + block.mlp.c_proj.bias
    last = blocks[-1]
    value = (
        _layer_norm(seq, last.ln_1) @ last.attn.in_proj_weight[2 * width :].T
        + last.attn.in_proj_bias[2 * width :]
    )
    out = value @ last.attn.out_proj.weight.T + last.attn.out_proj.bias
    dense = _layer_norm(out[:, 1:], visual.ln_post) @ visual.proj
    return dense.reshape(n, h, w, -1)


def test_dense_features_match_an_independent_computation_on_a_non_square_input(random_encoders):
    clip = random_encoders.language
    torch.manual_seed(1)
    x = torch.randn(2, 3, 224, 320)  # a 14 x 20 patch grid: the positional embedding is resized
    with torch.inference_mode():
        ours = clip.forward_dense(x)
        reference = _reference_dense(clip.model.visual, x)
    assert ours.shape == (2, 14, 20, 512)
    assert torch.allclose(ours, reference, atol=2e-4, rtol=1e-4), (ours - reference).abs().max()


def test_the_reference_grid_floors_the_long_side_and_drops_the_remainder(random_encoders):
    """torchvision Resize(224): the long side is int(224 * L / S); the stride-16 patch
    convolution then drops what is left over (1280x720 -> 224 x 398 px -> 14 x 24 patches)."""
    clip = random_encoders.language
    assert clip.grid_rule == "floor"
    assert clip.input_size(480, 640) == (224, 298) and clip.grid_size(480, 640) == (14, 18)
    assert clip.input_size(720, 1280) == (224, 398) and clip.grid_size(720, 1280) == (14, 24)
    assert clip.input_size(224, 298) == (224, 298) and clip.grid_size(224, 298) == (14, 18)
    assert clip.input_size(640, 480) == (298, 224) and clip.grid_size(640, 480) == (18, 14)  # portrait
    torch.manual_seed(3)
    x = torch.randn(1, 3, 224, 398)
    with torch.inference_mode():
        full, cropped = clip.forward_dense(x), clip.forward_dense(x[..., :384])
    assert full.shape == (1, 14, 24, 512)
    assert torch.equal(full, cropped)  # the last 14 pixel columns never reach a patch
    assert clip.encode_dense(torch.rand(1, 3, 120, 160)).shape == (1, 14, 18, 512)


def test_the_round_option_rounds_the_long_side_to_whole_patches(random_encoders, cpu):
    from otas_logs.models.clip import ClipEncoder

    rounded = ClipEncoder(
        random_encoders.language.model,
        cpu,
        short_side_px=224,
        normalization="imagenet",
        model_id="x",
        grid_rule="round",
    )
    assert rounded.input_size(480, 640) == (224, 304) and rounded.grid_size(480, 640) == (14, 19)
    assert rounded.input_size(720, 1280) == (224, 400) and rounded.grid_size(720, 1280) == (14, 25)
    assert rounded.grid_size(640, 480) == (19, 14)


def test_clip_normalization_option_selects_the_input_statistics(random_encoders, cpu):
    from otas_logs.models.clip import ClipEncoder

    model = random_encoders.language.model
    assert random_encoders.language.normalization == "imagenet"  # the reference's, in every paper preset
    encoders = {
        name: ClipEncoder(model, cpu, short_side_px=224, normalization=name, model_id="x")
        for name in ("clip", "imagenet")
    }
    images = torch.rand(1, 3, 224, 224)
    for name, (mean, std) in (("clip", (CLIP_MEAN, CLIP_STD)), ("imagenet", (IMAGENET_MEAN, IMAGENET_STD))):
        by_hand = (images - torch.tensor(mean).view(1, 3, 1, 1)) / torch.tensor(std).view(1, 3, 1, 1)
        with torch.inference_mode():
            expected = encoders[name].forward_dense(by_hand)
        assert torch.allclose(encoders[name].encode_dense(images), expected, atol=1e-5)
    clip_stats, imagenet_stats = (encoders[n].encode_dense(images) for n in ("clip", "imagenet"))
    assert not torch.allclose(clip_stats, imagenet_stats)


def test_text_embeddings_are_normalised_and_cached_by_prompt(random_encoders):
    import open_clip

    clip = random_encoders.text
    first = clip.encode_text(["a gravel road", "sky"])
    assert torch.allclose(first.norm(dim=-1), torch.ones(2), atol=1e-5)
    cached = clip.cached_prompts
    again = clip.encode_text(["sky", "a gravel road", "sky"])
    assert clip.cached_prompts == cached  # nothing new was encoded
    assert torch.equal(again[1], first[0]) and torch.equal(again[0], again[2])
    tokens = open_clip.get_tokenizer("ViT-B-16")(["sky"])
    with torch.inference_mode():
        direct = F.normalize(clip.model.encode_text(tokens), dim=-1)[0]
    assert torch.allclose(direct, first[1], atol=1e-6)
    assert clip.encode_text([]).shape == (0, 512)


def test_many_prompts_are_encoded_in_bounded_batches_without_autograd(random_encoders, cpu, monkeypatch):
    """Before: every missing prompt went through the text transformer in one pass (4 GB for 1000)."""
    from otas_logs.models.clip import TEXT_BATCH, ClipEncoder

    model = random_encoders.language.model
    sizes = []

    def spy(tokens):  # stands in for the transformer: 150 real prompts take minutes on a CPU
        sizes.append(tokens.shape[0])
        assert torch.is_inference_mode_enabled()
        return torch.randn(tokens.shape[0], 512)

    monkeypatch.setattr(model, "encode_text", spy)
    clip = ClipEncoder(model, cpu, short_side_px=224, normalization="imagenet", model_id="test")
    prompts = [f"prompt {i}" for i in range(2 * TEXT_BATCH + 22)]
    embedded = clip.encode_text(prompts + prompts[:5])
    assert sizes == [TEXT_BATCH, TEXT_BATCH, 22] and TEXT_BATCH <= 64
    assert embedded.shape == (len(prompts) + 5, 512) and clip.cached_prompts == len(prompts)
    assert torch.allclose(embedded.norm(dim=-1), torch.ones(len(prompts) + 5), atol=1e-5)
    assert torch.equal(embedded[0], embedded[len(prompts)])


def test_fp16_weights_are_the_layers_openais_loader_converts(random_encoders, cpu):
    """encoders.clip_weights = "fp16": convolutions, linear layers, the attention in-projections,
    proj, text_projection and class_embedding in fp16 (OpenAI's clip.load on CUDA); LayerNorms and
    embeddings stay fp32. The features are computed in fp16 (they differ from fp32's by fp16
    rounding, not more) and come back as float32; provenance says which weights ran."""
    import copy

    from otas_logs.models.clip import ClipEncoder, to_openai_fp16

    model = copy.deepcopy(random_encoders.language.model)
    to_openai_fp16(model)
    dtypes = {name: p.dtype for name, p in model.named_parameters()}
    half = [n for n, d in dtypes.items() if d == torch.float16]
    assert dtypes["visual.conv1.weight"] == torch.float16 and dtypes["visual.proj"] == torch.float16
    assert dtypes["visual.class_embedding"] == torch.float16 and dtypes["text_projection"] == torch.float16
    assert dtypes["visual.transformer.resblocks.0.attn.in_proj_weight"] == torch.float16
    assert dtypes["visual.transformer.resblocks.0.mlp.c_fc.bias"] == torch.float16
    assert all("ln_" not in n and "embedding" not in n.replace("class_embedding", "") for n in half)
    assert (
        dtypes["visual.positional_embedding"] == torch.float32
        and dtypes["token_embedding.weight"] == torch.float32
    )
    fp16 = ClipEncoder(model, cpu, short_side_px=224, normalization="imagenet", model_id="x")
    images = torch.rand(1, 3, 120, 160)
    ours, full = fp16.encode_dense(images), random_encoders.language.encode_dense(images)
    assert fp16.weights == "fp16" and random_encoders.language.weights == "fp32"
    assert random_encoders.provenance()["language_weights"] == "fp32"
    assert ours.dtype == torch.float32 and ours.shape == full.shape
    scale = float(full.abs().max())
    assert 0 < float((ours - full).abs().max()) < 1e-2 * scale
    text = fp16.encode_text(["gravel road"])
    assert text.dtype == torch.float32 and torch.allclose(
        text, random_encoders.text.encode_text(["gravel road"]), atol=2e-3
    )
