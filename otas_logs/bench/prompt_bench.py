"""``otas-logs bench prompt``: re-prompting speed on an annotated log (text encoder only).

Each repeat writes a full output (every kept chunk copied, new masks, similarity maps and overlays)
into the work folder and deletes it, so the numbers include the I/O a user's run has.
"""

from __future__ import annotations

import resource
import statistics
from dataclasses import dataclass
from pathlib import Path

from otas_logs.config.preset import Preset
from otas_logs.jobs.reprompt import PromptRequest, reprompt
from otas_logs.models.protocols import TextEncoder
from otas_logs.models.weights import WeightsSource
from otas_logs.stages.prompting import PromptSet

__all__ = ["PromptBench", "format_prompt_bench", "run_prompt_bench"]


@dataclass(frozen=True)
class PromptBench:
    log: Path
    log_mb: float
    frames: int
    seconds: tuple[float, ...]  # one per repeat
    peak_rss_mb: float

    @property
    def best_frames_per_s(self) -> float:
        return self.frames / min(self.seconds)

    @property
    def median_frames_per_s(self) -> float:
        return self.frames / statistics.median(self.seconds)

    def to_json_dict(self) -> dict:
        return {
            "log": str(self.log),
            "log_mb": round(self.log_mb, 1),
            "frames": self.frames,
            "seconds": [round(s, 3) for s in self.seconds],
            "best_frames_per_s": round(self.best_frames_per_s, 1),
            "median_frames_per_s": round(self.median_frames_per_s, 1),
            "peak_rss_mb": round(self.peak_rss_mb),
        }


def run_prompt_bench(
    annotated: Path,
    preset: Preset,
    text: TextEncoder,
    prompts: PromptSet,
    *,
    weights: WeightsSource,
    repeat: int,
    work_dir: Path,
) -> PromptBench:
    """Re-prompt an annotated log ``repeat`` times, each a full output written and deleted again.

    Args:
        annotated: The annotated MCAP (an ``otas-logs annotate`` output).
        preset: The preset the scores follow.
        text: The text encoder that annotated the log.
        prompts: The new classes.
        weights: Where ``text`` took its weights from.
        repeat: How many timed runs.
        work_dir: Where each run's output is written (created if missing); it is removed afterwards.

    Returns:
        The log's size in MB, the frames re-prompted, the seconds of each run and the peak RSS.

    Raises:
        InputNotFoundError: The log does not exist.
        InputLogError: It is not an annotated log of this text encoder, or is damaged.
    """
    work_dir.mkdir(parents=True, exist_ok=True)
    out = work_dir / f"{annotated.stem}.bench-prompt.mcap"
    seconds, frames = [], 0
    try:
        for _ in range(repeat):
            report = reprompt(
                PromptRequest(annotated, out, overwrite=True), preset, text, prompts, weights=weights
            )
            seconds.append(report.seconds)
            frames = report.frames
            out.unlink()  # not timed: replacing a large file costs the file system, not re-prompting
    finally:
        out.unlink(missing_ok=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return PromptBench(annotated, annotated.stat().st_size / 1e6, frames, tuple(seconds), peak_mb)


def format_prompt_bench(result: PromptBench) -> str:
    """Format a re-prompting benchmark for the terminal.

    Args:
        result: The result of :func:`run_prompt_bench`.

    Returns:
        Lines with the log and frames, the seconds of each run, best and median frames/s, and peak RSS.
    """
    runs = ", ".join(f"{s:.2f}" for s in result.seconds)
    return (
        f"{result.log} ({result.log_mb:.0f} MB): {result.frames} frames re-prompted\n"
        f"runs: {runs} s\n"
        f"frames/s: best {result.best_frames_per_s:.1f}, median {result.median_frames_per_s:.1f}\n"
        f"peak RSS: {result.peak_rss_mb:.0f} MB (process, models included)"
    )
