"""An offline TF buffer: ``/tf`` and ``/tf_static`` samples, lookups through any tree.

Static transforms hold at all times. Dynamic edges are interpolated (linear translation, slerp
rotation) and never extrapolated beyond ``tolerance_ns``. ``prune`` drops samples no pending
lookup can need, so a long log does not grow the buffer; each dynamic edge also keeps at most
``max_samples`` (stamps that never reach the pruning cut would otherwise grow it). A transform that
would close a loop in the tree is a :class:`TfCycleError`: every lookup through a loop would
meet itself and give a wrong pose.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

from otas_logs.errors import InputLogError, OtasError
from otas_logs.geometry.series import ExtrapolationError, sample_at
from otas_logs.geometry.transforms import RigidTransform

__all__ = ["TfBuffer", "TfCycleError", "TfLookupError"]

# 10 s of a 1 kHz transform: far more than a lookup window needs, a few MB per edge.
MAX_EDGE_SAMPLES = 10_000


class TfLookupError(OtasError):
    """Two frames are not connected in the TF tree, or a frame is unknown."""


class TfCycleError(InputLogError):
    """A transform would make a frame its own ancestor; the message names the frames of the loop."""


@dataclass
class _DynamicEdge:
    stamps_ns: list[int] = field(default_factory=list)
    transforms: list[RigidTransform] = field(default_factory=list)

    def add(self, stamp_ns: int, transform: RigidTransform, limit: int) -> int:
        """Insert in stamp order; returns how many of the oldest samples the bound dropped."""
        if not self.stamps_ns or stamp_ns > self.stamps_ns[-1]:
            self.stamps_ns.append(stamp_ns)
            self.transforms.append(transform)
        else:
            i = bisect.bisect_left(self.stamps_ns, stamp_ns)
            if i < len(self.stamps_ns) and self.stamps_ns[i] == stamp_ns:
                self.transforms[i] = transform  # a repeated stamp replaces the sample
                return 0
            self.stamps_ns.insert(i, stamp_ns)
            self.transforms.insert(i, transform)
        over = len(self.stamps_ns) - limit
        if over > 0:
            del self.stamps_ns[:over]
            del self.transforms[:over]
        return max(over, 0)

    def prune(self, before_ns: int) -> None:
        # keep the last sample before the cut: lookups just after it interpolate from there
        i = bisect.bisect_left(self.stamps_ns, before_ns) - 1
        if i > 0:
            del self.stamps_ns[:i]
            del self.transforms[:i]


class TfBuffer:
    """Transforms between named frames; ``lookup(target, source, t)`` returns ``target_from_source``."""

    def __init__(self, *, tolerance_ns: int = 0, max_samples: int = MAX_EDGE_SAMPLES) -> None:
        self.tolerance_ns = tolerance_ns
        self.max_samples = max_samples
        self._parent: dict[str, str] = {}
        self._static: dict[str, RigidTransform] = {}
        self._dynamic: dict[str, _DynamicEdge] = {}

    def add(self, parent: str, child: str, stamp_ns: int, transform: RigidTransform, *, static: bool) -> int:
        """Record ``parent_from_child`` at ``stamp_ns`` (ignored for static transforms).

        Returns how many old samples of the edge its bound dropped; raises TfCycleError when
        ``child`` is already an ancestor of ``parent`` (or is ``parent``)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")  # tf2 drops leading slashes
        if self._parent.get(child) != parent:  # a new edge: the only way a loop can form
            self._refuse_cycle(parent, child)
        self._parent[child] = parent
        if static:
            self._static[child] = transform
            self._dynamic.pop(child, None)
            return 0
        return self._dynamic.setdefault(child, _DynamicEdge()).add(stamp_ns, transform, self.max_samples)

    def _refuse_cycle(self, parent: str, child: str) -> None:
        ancestors = [parent]  # parent, its parent, ...: the tree has no loop yet, so this ends
        while ancestors[-1] != child and ancestors[-1] in self._parent:
            ancestors.append(self._parent[ancestors[-1]])
        if ancestors[-1] == child:
            loop = " -> ".join([*reversed(ancestors), child])
            raise TfCycleError(
                f"TF cycle: {loop} (each frame the parent of the next); "
                f"the transform {parent} -> {child} would make {child!r} its own ancestor"
            )

    @property
    def frames(self) -> set[str]:
        return set(self._parent) | set(self._parent.values())

    def root(self, frame: str) -> str:
        return self._chain(frame)[-1]

    def _chain(self, frame: str) -> list[str]:
        chain = [frame.lstrip("/")]
        while chain[-1] in self._parent and len(chain) <= len(self._parent):
            chain.append(self._parent[chain[-1]])
        return chain

    def _edge(self, child: str, stamp_ns: int) -> RigidTransform:
        if child in self._static:
            return self._static[child]
        edge = self._dynamic[child]
        label = f"{self._parent[child]} -> {child}"
        return sample_at(
            edge.stamps_ns, edge.transforms, stamp_ns, tolerance_ns=self.tolerance_ns, label=label
        )

    def _up(self, chain: list[str], stamp_ns: int) -> RigidTransform:
        """``chain[-1]_from_chain[0]`` along a chain of parents."""
        result = RigidTransform()
        for child in reversed(chain[:-1]):
            result = result.compose(self._edge(child, stamp_ns))
        return result

    def lookup(self, target: str, source: str, stamp_ns: int) -> RigidTransform:
        """``target_from_source`` at ``stamp_ns``; raises TfLookupError or ExtrapolationError."""
        known = self.frames
        for name in (target, source):
            if name.lstrip("/") not in known:
                listed = ", ".join(sorted(known)) or "none"
                raise TfLookupError(f"TF frame {name!r} is not in the TF tree (frames: {listed})")
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in set(up_target)), None)
        if common is None:
            raise TfLookupError(
                f"no TF path between {target!r} and {source!r} "
                f"(their tree roots are {up_target[-1]!r} and {up_source[-1]!r})"
            )
        common_from_source = self._up(up_source[: up_source.index(common) + 1], stamp_ns)
        common_from_target = self._up(up_target[: up_target.index(common) + 1], stamp_ns)
        return common_from_target.inverse().compose(common_from_source)

    def can_lookup(self, target: str, source: str, stamp_ns: int) -> bool:
        """Whether :meth:`lookup` would succeed now (later samples may still make it succeed)."""
        try:
            self.lookup(target, source, stamp_ns)
        except (TfLookupError, ExtrapolationError):
            return False
        return True

    def covers(self, target: str, source: str, stamp_ns: int) -> bool:
        """Whether every dynamic edge between the frames has a sample at or after ``stamp_ns``."""
        chain = set(self._chain(source)) ^ set(self._chain(target))
        return all(self._dynamic[c].stamps_ns[-1] >= stamp_ns for c in chain if c in self._dynamic)

    def prune(self, before_ns: int) -> None:
        for edge in self._dynamic.values():
            edge.prune(before_ns)
