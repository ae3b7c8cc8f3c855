"""Progress of long work. Jobs take a :data:`Progress` factory and report each frame to what it
yields; by default nothing is shown (:func:`no_progress`). The CLI passes :func:`frame_progress`:
frames done, frames/s and ETA on stderr (tqdm)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from otas_logs.frames.options import ReaderOptions
    from otas_logs.sources.summary import LogSummary

__all__ = ["Progress", "frame_progress", "frames_to_expect", "no_progress", "step_progress"]

# (expected frame count or None, what is being done) -> a context yielding "one more frame done"
Progress = Callable[[int | None, str], AbstractContextManager[Callable[[], None]]]


@contextlib.contextmanager
def no_progress(total: int | None, description: str) -> Iterator[Callable[[], None]]:
    """The library's default: progress goes nowhere.

    Args:
        total: The frames expected, or None (unused).
        description: What is being done (unused).

    Yields:
        A function that marks one more frame done, and does nothing.
    """
    yield lambda: None


def frame_progress(total: int | None, description: str) -> AbstractContextManager[Callable[[], None]]:
    """Show a tqdm bar of frames done on stderr; the bar hides itself when not a terminal.

    Args:
        total: The frames expected, or None when unknown.
        description: What is being done, shown before the bar.

    Returns:
        A context manager that yields a function marking one more frame done.
    """
    return _bar(total, description, "frame", " frames")


def step_progress(total: int | None, description: str) -> AbstractContextManager[Callable[[], None]]:
    """As :func:`frame_progress`, for steps the description names (keyframes of a pass, iterations)."""
    return _bar(total, description, "", "")


@contextlib.contextmanager
def _bar(total: int | None, description: str, unit: str, counted: str) -> Iterator[Callable[[], None]]:
    from tqdm import tqdm  # noqa: PLC0415

    with tqdm(
        total=total,
        desc=description,
        unit=unit,
        file=sys.stderr,
        dynamic_ncols=True,
        disable=None,  # None: shown on a terminal only, so logs and CI output stay clean
        bar_format=f"{{desc}}: {{n_fmt}}/{{total_fmt}}{counted} |{{bar}}| {{rate_fmt}} ETA {{remaining}}",
    ) as bar:
        yield lambda: bar.update(1)


def frames_to_expect(summary: LogSummary, rgb_topic: str, options: ReaderOptions | None) -> int | None:
    """The progress total: colour messages after --stride and --max-frames (None: unknown).
    Keyframe gating can only lower it."""
    for topic in summary.topics:
        if topic.topic == rgb_topic and topic.count:
            stride = max(1, options.stride if options else 1)
            count = -(-topic.count // stride)  # the reader keeps frames 0, stride, 2 stride, ...
            if options is not None and options.max_frames is not None:
                count = min(count, options.max_frames)
            return count
    return None
