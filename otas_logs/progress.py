"""Progress display for long work: frames done, frames/s and ETA on stderr (tqdm)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator

__all__ = ["frame_progress"]


@contextlib.contextmanager
def frame_progress(total: int | None, description: str) -> Iterator[Callable[[], None]]:
    """Yield a function that marks one more frame done; the bar hides itself when not a terminal."""
    from tqdm import tqdm  # noqa: PLC0415

    with tqdm(
        total=total,
        desc=description,
        unit="frame",
        file=sys.stderr,
        dynamic_ncols=True,
        disable=None,  # None: shown on a terminal only, so logs and CI output stay clean
        bar_format="{desc}: {n_fmt}/{total_fmt} frames |{bar}| {rate_fmt} ETA {remaining}",
    ) as bar:
        yield lambda: bar.update(1)
