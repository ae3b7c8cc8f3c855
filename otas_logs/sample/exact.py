"""Vector products whose bits do not depend on the CPU: the sample's bytes are test data.

numpy's ``@`` goes to BLAS and ``einsum`` to its own SIMD loops, and both pick kernels by CPU
(AVX2, AVX-512) that sum in different orders, so the last bits of a product differ between
machines. Elementwise multiply and add are correctly rounded everywhere: these sum in one order.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dot", "norm", "transform"]


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over the last axis of ``a * b`` (broadcast), in index order: ``a @ b`` for a vector ``b``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def norm(a: np.ndarray) -> np.ndarray:
    """Euclidean length over the last axis."""
    return np.sqrt(dot(a, a))


def transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``points @ matrix.T`` for points (..., K) and a matrix (M, K): each point times the matrix."""
    points, matrix = np.asarray(points, dtype=np.float64), np.asarray(matrix, dtype=np.float64)
    return dot(points[..., None, :], matrix)
