"""Deterministic procedural noise for textures: hashed value noise and fractal sums (numpy).

Noise is a function of world position, so a surface point keeps its colour in every frame.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["fbm", "value_noise"]

_TABLE_BITS = 16
_STEP = (73856093, 19349663, 83492791)  # large primes: lattice axes hash to unrelated slots


@lru_cache(maxsize=8)
def _lattice_table(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random(1 << _TABLE_BITS)


def value_noise(points: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] at points (N, 3), one lattice cell per unit."""
    table = _lattice_table(seed)
    mask = (1 << _TABLE_BITS) - 1
    cell = np.floor(points)
    frac = points - cell
    weight = frac * frac * (3.0 - 2.0 * frac)  # smoothstep: continuous first derivative
    base = cell.astype(np.int64)
    hx0, hy0, hz0 = (base[:, i] * _STEP[i] for i in range(3))
    hx1, hy1, hz1 = hx0 + _STEP[0], hy0 + _STEP[1], hz0 + _STEP[2]
    corners = [table[(hx ^ hy ^ hz) & mask] for hx in (hx0, hx1) for hy in (hy0, hy1) for hz in (hz0, hz1)]
    wx, wy, wz = weight[:, 0], weight[:, 1], weight[:, 2]
    # trilinear blend; corners are ordered (x, y, z) with z fastest
    x00 = corners[0] + (corners[4] - corners[0]) * wx
    x01 = corners[1] + (corners[5] - corners[1]) * wx
    x10 = corners[2] + (corners[6] - corners[2]) * wx
    x11 = corners[3] + (corners[7] - corners[3]) * wx
    y0 = x00 + (x10 - x00) * wy
    y1 = x01 + (x11 - x01) * wy
    return y0 + (y1 - y0) * wz


def fbm(points: np.ndarray, seed: int, *, scale_m: float, octaves: int = 3) -> np.ndarray:
    """Fractal sum of value noise in [0, 1]; ``scale_m`` is the size of the coarsest feature."""
    total = np.zeros(len(points))
    amplitude, norm = 1.0, 0.0
    frequency = 1.0 / scale_m
    for octave in range(octaves):
        total += amplitude * value_noise(points * frequency, seed + 7919 * octave)
        norm += amplitude
        amplitude *= 0.5
        frequency *= 2.0
    return total / norm
