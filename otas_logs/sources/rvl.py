"""RVL, the lossless depth codec of image_transport's ``compressedDepth rvl`` (Wilson, "Fast
Lossless Depth Image Compression", ISS 2017), decoded with numpy.

The stream is 32-bit little-endian words, each holding eight 4-bit nibbles, most significant
first. Numbers are written in 3-bit groups, least significant first, a nibble's top bit saying
another group follows. The numbers alternate: a count of zero pixels, a count of non-zero pixels,
then one zigzag-coded difference to the previous non-zero pixel for each of those. The previous
value carries across runs, so all differences together are one cumulative sum.
"""

from __future__ import annotations

import numpy as np

from otas_logs.errors import SchemaError

__all__ = ["decode_rvl"]


def _numbers(stream: bytes) -> np.ndarray:
    """Every variable-length number in the stream, in order (int64)."""
    if len(stream) % 4:  # the encoder writes whole words: a cut stream would decode to wrong pixels
        raise SchemaError(f"RVL stream of {len(stream)} bytes: not whole 32-bit words (truncated)")
    words = np.frombuffer(stream, "<u4")
    shifts = np.arange(28, -1, -4, dtype=np.uint32)
    nibbles = ((words[:, None] >> shifts) & 0xF).astype(np.int64).ravel()
    ends = np.flatnonzero((nibbles & 8) == 0)  # the last nibble of each number
    if ends.size == 0:
        return np.zeros(0, np.int64)
    nibbles = nibbles[: ends[-1] + 1]
    starts = np.concatenate(([0], ends[:-1] + 1))
    group_of = np.repeat(np.arange(starts.size), ends - starts + 1)
    position = np.arange(nibbles.size) - starts[group_of]
    if position.max() > 10:  # more than 33 bits: not a depth stream
        raise SchemaError("RVL stream: a number longer than 33 bits (corrupt data)")
    return np.add.reduceat((nibbles & 7) << (3 * position), starts)


def decode_rvl(stream: bytes, num_pixels: int) -> np.ndarray:
    """``num_pixels`` uint16 values from an RVL stream; a stream that ends early or whose runs
    overrun the image is a :class:`SchemaError`, as is one longer than RVL can make of that many
    pixels (image_transport's worst case, 3 N + 12 bytes): decoding expands it 100-fold."""
    if len(stream) > 3 * num_pixels + 12:
        raise SchemaError(
            f"RVL stream of {len(stream)} bytes for {num_pixels} pixels: longer than RVL writes"
        )
    numbers = _numbers(stream)
    runs: list[tuple[int, int, int]] = []  # (zeros, non-zeros, index of the first difference)
    i, decoded = 0, 0
    while decoded < num_pixels:
        if i + 1 >= numbers.size:
            raise SchemaError(f"RVL stream ends after {decoded} of {num_pixels} pixels")
        zeros, nonzeros = int(numbers[i]), int(numbers[i + 1])
        if decoded + zeros + nonzeros > num_pixels:
            raise SchemaError(f"RVL stream: a run overruns the image of {num_pixels} pixels (corrupt data)")
        if i + 2 + nonzeros > numbers.size:
            raise SchemaError(f"RVL stream ends after {decoded + zeros} of {num_pixels} pixels")
        runs.append((zeros, nonzeros, i + 2))
        decoded += zeros + nonzeros
        i += 2 + nonzeros
    out = np.zeros(num_pixels, np.uint16)
    if not runs:
        return out
    positive = np.concatenate([numbers[first : first + n] for _, n, first in runs])
    deltas = (positive >> 1) ^ -(positive & 1)  # zigzag back to a signed difference
    values = (np.cumsum(deltas) & 0xFFFF).astype(np.uint16)  # the codec's 16-bit arithmetic
    zero_runs = np.array([z for z, _, _ in runs])
    lengths = np.array([n for _, n, _ in runs])
    run_starts = np.cumsum(zero_runs + lengths) - lengths  # where each run's non-zero pixels begin
    index = np.repeat(run_starts - np.cumsum(lengths) + lengths, lengths) + np.arange(values.size)
    out[index] = values
    return out
