"""Transformer blocks of the two encoders, computed with fewer memory passes, bit for bit the same.

open_clip's and timm's block modules allocate a new tensor for every intermediate: the QuickGELU of
CLIP takes three passes over a (B, L, 3072) tensor and two allocations, and each residual and layer
scale one more. On a CPU these passes cost 10-15% of an encoder beside its matrix products. The
functions here read the modules' own parameters (no copies) and apply the same operations in the
same order, in place where a tensor has no other reader, so the result is identical (``torch.equal``
in ``tests/models/test_vit_blocks.py``). A block of another shape (a newer library adding a norm, a
gate or a layer scale) is not ours to rewrite: :func:`clip_block` and :func:`dinov2_block` then call
the module itself.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from otas_logs.errors import ShapeError

__all__ = ["clip_block", "dinov2_block", "is_plain_clip_block", "is_plain_dinov2_block"]

_QUICK_GELU_SCALE = 1.702  # open_clip's QuickGELU: x * sigmoid(1.702 x)


def is_plain_clip_block(block: nn.Module) -> bool:
    """An open_clip ``ResidualAttentionBlock`` as ViT-B/16 builds it: fused in-projection, QuickGELU,
    no layer scale, no q/k norm, no inner norm or head scale."""
    from open_clip.transformer import QuickGELU  # noqa: PLC0415  (only where CLIP is built)

    attn = getattr(block, "attn", None)
    mlp = getattr(block, "mlp", None)
    return (
        not block.training  # dropout and the like: only inference is rewritten
        and attn is not None
        and mlp is not None
        and getattr(attn, "use_sdpa", False) is True
        and getattr(attn, "in_proj_weight", None) is not None
        and getattr(attn, "in_proj_bias", None) is not None
        and getattr(attn, "logit_scale", "missing") is None
        and getattr(attn, "head_scale", "missing") is None
        and all(isinstance(getattr(attn, n, None), nn.Identity) for n in ("ln_q", "ln_k", "ln_inner"))
        and all(isinstance(getattr(block, n, None), nn.Identity) for n in ("ls_1", "ls_2"))
        and not hasattr(block, "ln_1_kv")
        and isinstance(getattr(mlp, "gelu", None), QuickGELU)
        and _plain_layer_norm(getattr(block, "ln_1", None))
        and _plain_layer_norm(getattr(block, "ln_2", None))
    )


def is_plain_dinov2_block(block: nn.Module) -> bool:
    """A timm ``Block`` as DINOv2 ViT-S/14 builds it: fused qkv with SDPA, exact GELU, layer scale."""
    attn = getattr(block, "attn", None)
    mlp = getattr(block, "mlp", None)
    qkv = getattr(attn, "qkv", None)
    return (
        not block.training
        and attn is not None
        and mlp is not None
        and isinstance(qkv, nn.Linear)
        and qkv.bias is not None
        and attn.num_heads * attn.head_dim == qkv.in_features == getattr(attn, "attn_dim", qkv.in_features)
        and getattr(attn, "fused_attn", False) is True
        and getattr(attn, "gate", None) is None
        and all(isinstance(getattr(attn, n, None), nn.Identity) for n in ("q_norm", "k_norm", "norm"))
        and all(isinstance(getattr(block, n, None), nn.Identity) for n in ("drop_path1", "drop_path2"))
        and all(hasattr(getattr(block, n, None), "gamma") for n in ("ls1", "ls2"))
        and isinstance(getattr(mlp, "act", None), nn.GELU)
        and getattr(mlp.act, "approximate", None) == "none"
        and isinstance(getattr(mlp, "norm", None), nn.Identity)
        and _plain_layer_norm(getattr(block, "norm1", None))
        and _plain_layer_norm(getattr(block, "norm2", None))
    )


def _plain_layer_norm(norm: object) -> bool:
    """torch's LayerNorm, or a subclass that computes it the same way: open_clip's casts back to
    the input dtype (a no-op in fp32, and the next linear casts under autocast), timm's may use its
    fast-norm kernels, which are not F.layer_norm."""
    return isinstance(norm, nn.LayerNorm) and not getattr(norm, "fast_norm", False)


def _parts(block: nn.Module, *names: str) -> tuple[Any, ...]:
    """The submodules a block rewrite reads (checked by ``is_plain_*`` first; untyped in the libraries)."""
    return tuple(getattr(block, n) for n in names)


def _check_tokens(x: torch.Tensor, width: int) -> None:
    if x.ndim != 3 or x.shape[-1] != width:
        raise ShapeError("tokens", f"(B, L, {width})", tuple(x.shape))


def _layer_norm(x: torch.Tensor, norm: Any) -> torch.Tensor:
    return F.layer_norm(x, norm.normalized_shape, norm.weight, norm.bias, norm.eps)


def _residual(out: torch.Tensor, x: torch.Tensor, gamma: torch.Tensor | None = None) -> torch.Tensor:
    """``x + out`` (times ``gamma`` first), in ``out``'s memory when that keeps the dtype: under
    autocast ``out`` is bf16 and the stream fp32, and promotion must give fp32 as the module does."""
    if gamma is not None:
        out = out.mul_(gamma) if out.dtype == torch.promote_types(out.dtype, gamma.dtype) else out * gamma
    return out.add_(x) if out.dtype == torch.promote_types(out.dtype, x.dtype) else x + out


def _self_attention(
    x: torch.Tensor, qkv_weight: torch.Tensor, qkv_bias: torch.Tensor, heads: int, scale: float | None
) -> torch.Tensor:
    """(B, L, C) -> (B, L, C): fused projection, SDPA on strided views, heads merged."""
    batch, length, width = x.shape
    qkv = F.linear(x, qkv_weight, qkv_bias).view(batch, length, 3, heads, width // heads)
    q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)
    out = F.scaled_dot_product_attention(q, k, v, scale=scale)
    return out.transpose(1, 2).reshape(batch, length, width)


def clip_block(x: torch.Tensor, block: nn.Module) -> torch.Tensor:
    """One open_clip residual attention block on (B, L, C) tokens, in inference."""
    if not is_plain_clip_block(block):
        return block(x)
    attn, mlp, ln_1, ln_2 = _parts(block, "attn", "mlp", "ln_1", "ln_2")
    _check_tokens(x, attn.in_proj_weight.shape[1])
    normed = _layer_norm(x, ln_1)
    mixed = _self_attention(normed, attn.in_proj_weight, attn.in_proj_bias, attn.num_heads, attn.scale)
    x = _residual(F.linear(mixed, attn.out_proj.weight, attn.out_proj.bias), x)
    hidden = F.linear(_layer_norm(x, ln_2), mlp.c_fc.weight, mlp.c_fc.bias)
    gate = hidden * _QUICK_GELU_SCALE
    hidden.mul_(gate.sigmoid_())
    del gate
    return _residual(F.linear(hidden, mlp.c_proj.weight, mlp.c_proj.bias), x)


def dinov2_block(x: torch.Tensor, block: nn.Module) -> torch.Tensor:
    """One timm DINOv2 block (layer scale, exact GELU) on (B, L, C) tokens, in inference."""
    if not is_plain_dinov2_block(block):
        return block(x)
    attn, mlp, norm1, norm2, ls1, ls2 = _parts(block, "attn", "mlp", "norm1", "norm2", "ls1", "ls2")
    _check_tokens(x, attn.qkv.weight.shape[1])
    mixed = _self_attention(_layer_norm(x, norm1), attn.qkv.weight, attn.qkv.bias, attn.num_heads, None)
    x = _residual(F.linear(mixed, attn.proj.weight, attn.proj.bias), x, ls1.gamma)
    hidden = F.gelu(F.linear(_layer_norm(x, norm2), mlp.fc1.weight, mlp.fc1.bias))
    return _residual(F.linear(hidden, mlp.fc2.weight, mlp.fc2.bias), x, ls2.gamma)
