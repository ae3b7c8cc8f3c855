"""A time series of one frame's transform, interpolated like a tf2 buffer.

Between two samples, translation is interpolated linearly and rotation by slerp. Lookups outside
the sampled range by more than ``tolerance_ns`` raise instead of extrapolating.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

from otas_logs.errors import OtasError
from otas_logs.geometry.transforms import RigidTransform, interpolate_transform

__all__ = ["ExtrapolationError", "TransformSeries", "sample_at"]


class ExtrapolationError(OtasError):
    """A transform was looked up outside the time range its samples cover."""


@dataclass(frozen=True)
class TransformSeries:
    """Samples ``parent_from_child`` at strictly increasing ``stamps_ns``."""

    parent_frame: str
    child_frame: str
    stamps_ns: tuple[int, ...]
    transforms: tuple[RigidTransform, ...]

    def __post_init__(self) -> None:
        if len(self.stamps_ns) != len(self.transforms) or not self.stamps_ns:
            raise ValueError("TransformSeries needs one transform per stamp and at least one sample")
        if any(b <= a for a, b in zip(self.stamps_ns, self.stamps_ns[1:], strict=False)):
            raise ValueError("TransformSeries stamps must be strictly increasing")

    @classmethod
    def from_samples(
        cls, parent_frame: str, child_frame: str, samples: Sequence[tuple[int, RigidTransform]]
    ) -> TransformSeries:
        ordered = sorted(samples, key=lambda s: s[0])
        return cls(parent_frame, child_frame, tuple(s for s, _ in ordered), tuple(t for _, t in ordered))

    def at(self, stamp_ns: int, *, tolerance_ns: int = 0) -> RigidTransform:
        """The interpolated transform at ``stamp_ns``; the nearest sample within the tolerance."""
        label = f"{self.parent_frame} -> {self.child_frame}"
        return sample_at(self.stamps_ns, self.transforms, stamp_ns, tolerance_ns=tolerance_ns, label=label)


def sample_at(
    stamps_ns: Sequence[int],
    transforms: Sequence[RigidTransform],
    stamp_ns: int,
    *,
    tolerance_ns: int,
    label: str,
) -> RigidTransform:
    """Interpolate sorted samples at ``stamp_ns``; beyond either end only within the tolerance."""
    i = bisect.bisect_left(stamps_ns, stamp_ns)
    if i < len(stamps_ns) and stamps_ns[i] == stamp_ns:
        return transforms[i]
    if i == 0 or i == len(stamps_ns):
        edge = 0 if i == 0 else len(stamps_ns) - 1
        if abs(stamps_ns[edge] - stamp_ns) <= tolerance_ns:
            return transforms[edge]
        raise ExtrapolationError(
            f"{label}: no transform at {stamp_ns} ns (samples cover {stamps_ns[0]}..{stamps_ns[-1]} ns)"
        )
    alpha = (stamp_ns - stamps_ns[i - 1]) / (stamps_ns[i] - stamps_ns[i - 1])
    return interpolate_transform(transforms[i - 1], transforms[i], alpha)
