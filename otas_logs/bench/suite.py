"""``otas-logs bench all``: every benchmark in one run and one table.

Full mode is sized for a GPU machine (the 2D presets with and without refinement, batch sizes
1/4/16, fp32 and bf16 at 1280x720; the map for 10/50/250 views; annotate end to end on a generated
720p log); ``quick`` is a tiny version that checks the whole suite runs on a CPU in about a minute.
Weights are always seeded random (nothing is downloaded): the numbers are speed and memory only.
Generated logs and outputs live in a temporary folder removed at the end.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from otas_logs.bench.annotate_bench import E2E_TARGET, run_annotate_bench
from otas_logs.bench.map_bench import run_map_bench
from otas_logs.bench.model_bench import BENCH_PROMPTS, bench_encoders
from otas_logs.bench.reader_bench import peak_rss_mb
from otas_logs.config.preset import load_preset, preset_names
from otas_logs.jobs.setup import ModelSetup, resolve_models
from otas_logs.models.runtime import Runtime, bf16_supported

if TYPE_CHECKING:
    from otas_logs.models.build import EncoderSet

__all__ = ["SuiteRow", "format_suite", "run_bench_suite"]


@dataclass(frozen=True)
class SuiteRow:
    benchmark: str  # model, map or annotate
    preset: str
    refine: bool
    batch: int
    precision: str
    size: str  # WIDTHxHEIGHT
    frames_per_s: float  # views/s for the map
    ms_per_frame: float
    peak_mb: float | None  # CUDA peak of this row on a GPU, process peak RSS on the CPU
    note: str = ""

    def to_json_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class _Plan:
    """What one suite run measures; ``quick`` shrinks every part of it."""

    presets: tuple[str, ...]
    refine: tuple[bool, ...]
    batches: tuple[int, ...]
    precisions: tuple[str, ...]
    width: int
    height: int
    frames: int  # per model row, after one warm-up batch that is not counted
    map_counts: tuple[int, ...]
    map_size: tuple[int, int]
    map_overrides: tuple[str, ...]
    annotate_frames: int
    annotate_refine: bool
    note: str  # on the model rows without refinement: what this mode leaves out


def _plan(device: torch.device, quick: bool) -> _Plan:

    if quick:
        return _Plan(
            presets=("small",),
            refine=(False,),
            batches=(1, 4),
            precisions=("fp32",),
            width=160,
            height=120,
            frames=2,
            map_counts=(2, 4),
            map_size=(160, 120),
            map_overrides=("alignment.grid_size=16", "runtime.batch_size=2"),
            annotate_frames=6,
            annotate_refine=False,
            note="quick: no refinement (SAM on a CPU is too slow for a minute)",
        )
    # Every 2D preset; the spatial ones are measured by the map rows.
    presets = tuple(n for n in preset_names() if load_preset(n).spatial is None)
    bf16 = bf16_supported(device)
    return _Plan(
        presets=("small", *(n for n in presets if n != "small")),
        refine=(False, True),
        batches=(1, 4, 16),
        precisions=("fp32", "bf16") if bf16 else ("fp32",),
        width=1280,
        height=720,
        frames=32,
        map_counts=(10, 50, 250),
        map_size=(640, 480),  # the size of `bench map`, so the numbers compare
        map_overrides=(),
        annotate_frames=64,
        annotate_refine=True,
        note="" if bf16 else "bf16 skipped: this CPU has no native bf16",
    )


def run_bench_suite(
    *,
    device: str = "auto",
    quick: bool = False,
    work_dir: str | Path | None = None,
    progress: Callable[[SuiteRow], None] | None = None,
) -> list[SuiteRow]:
    """Run every benchmark (model, map, annotate) with seeded random weights.

    The generated logs go to a temporary folder (under ``work_dir`` if given) that is removed afterwards.

    Args:
        device: ``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA if available).
        quick: Run the tiny version that checks the suite on a CPU in about a minute.
        work_dir: Where the temporary folder is made (None: the system's temporary folder).
        progress: Sees each row as it is measured, or None.

    Returns:
        The rows in the order measured: model rows, map rows, then the annotate row.

    Raises:
        UsageError: ``device`` is not a torch device, or is CUDA where none is available.
    """
    report = progress or (lambda _row: None)
    probe = resolve_models("small", weights="random", device=device)
    plan = _plan(probe.runtime.device, quick)
    rows: list[SuiteRow] = []
    warned = [False]  # the random-weights warning once, not once per model load

    def keep(row: SuiteRow) -> None:
        rows.append(row)
        report(row)

    for row in _model_rows(plan, device, warned):
        keep(row)
    for row in _map_rows(plan, device, warned):
        keep(row)
    with tempfile.TemporaryDirectory(prefix="otas-bench-", dir=work_dir) as tmp:
        keep(_annotate_row(plan, device, Path(tmp), warned))
    return rows


def _setup(preset: str, overrides: tuple[str, ...], device: str, *, refine: bool = False) -> ModelSetup:
    return resolve_models(preset, overrides=overrides, refine=refine, weights="random", device=device)


def _build(setup: ModelSetup, warned: list[bool], *, refine: bool) -> EncoderSet:
    encoders = setup.build(refiner=refine, warn=not warned[0])
    warned[0] = True
    return encoders


def _reset_peak(runtime: Runtime) -> None:
    if runtime.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(runtime.device)


def _peak(runtime: Runtime) -> float:
    if runtime.device.type == "cuda":
        return torch.cuda.max_memory_allocated(runtime.device) / 2**20
    return peak_rss_mb()


def _model_rows(plan: _Plan, device: str, warned: list[bool]) -> Iterator[SuiteRow]:

    size = f"{plan.width}x{plan.height}"
    for name in plan.presets:
        for refine in plan.refine:
            base = _setup(name, (), device, refine=refine)
            if refine and base.preset.refine.refiner == "none":
                continue  # the preset has no refiner: the row without refinement says it all
            for precision in plan.precisions:
                # One model load per precision; the batch size only changes how frames are grouped.
                precision_set = (f"runtime.precision={precision}",)
                encoders = _build(_setup(name, precision_set, device, refine=refine), warned, refine=refine)
                for batch in plan.batches:
                    preset = _setup(
                        name, (*precision_set, f"runtime.batch_size={batch}"), device, refine=refine
                    )
                    r = bench_encoders(
                        preset.preset,
                        encoders,
                        width=plan.width,
                        height=plan.height,
                        frames=plan.frames,
                    )
                    yield SuiteRow(
                        "model",
                        name,
                        refine,
                        batch,
                        r.precision,
                        size,
                        r.frames_per_s,
                        1000.0 / r.frames_per_s,
                        r.peak_cuda_mb if r.peak_cuda_mb is not None else r.peak_rss_mb,
                        plan.note if not refine else "",
                    )
                del encoders  # free the models before the next load (GPU memory)


def _map_rows(plan: _Plan, device: str, warned: list[bool]) -> Iterator[SuiteRow]:

    setup = _setup("spatial", plan.map_overrides, device)
    encoders = _build(setup, warned, refine=False)
    width, height = plan.map_size
    results = run_map_bench(setup.preset, encoders, list(plan.map_counts), width=width, height=height)
    for r in results:
        views_per_s = r.views / r.seconds
        yield SuiteRow(
            "map",
            setup.preset.name,
            False,
            setup.preset.runtime.batch_size,
            setup.runtime.precision_name,
            f"{width}x{height}",
            views_per_s,
            1000.0 / views_per_s,
            r.peak_cuda_mb if r.peak_cuda_mb is not None else r.peak_rss_mb,
            f"{r.views} views, {r.voxels} voxels, d={r.grid_size}",
        )


def _annotate_row(plan: _Plan, device: str, tmp: Path, warned: list[bool]) -> SuiteRow:

    refine = plan.annotate_refine
    setup = _setup("small", (), device, refine=refine)
    encoders = _build(setup, warned, refine=refine)
    _reset_peak(setup.runtime)
    r = run_annotate_bench(
        setup.preset,
        encoders,
        BENCH_PROMPTS,
        frames=plan.annotate_frames,
        width=plan.width,
        height=plan.height,
        work_dir=tmp,
    )
    verdict = "ok" if r.ratio <= E2E_TARGET else "over"
    return SuiteRow(
        "annotate",
        "small",
        refine,
        r.batch_size,
        r.precision,
        f"{r.width}x{r.height}",
        r.frames / r.end_to_end_s,
        1000.0 * r.end_to_end_s / r.frames,
        _peak(setup.runtime),
        f"{r.frames} frames, end-to-end/model-only {r.ratio:.2f} (target <= {E2E_TARGET}: {verdict})",
    )


_COLUMNS = ("benchmark", "preset", "refine", "batch", "precision", "size", "frames/s", "ms/frame", "peak MB")


def _cells(row: SuiteRow) -> list[str]:
    peak = "-" if row.peak_mb is None else f"{row.peak_mb:.0f}"
    return [
        row.benchmark,
        row.preset,
        "yes" if row.refine else "no",
        str(row.batch),
        row.precision,
        row.size,
        f"{row.frames_per_s:.2f}",
        f"{row.ms_per_frame:.1f}",
        peak,
    ]


def format_suite(rows: list[SuiteRow]) -> str:
    """Format suite rows as one aligned table; the note column is last and not padded (free text).

    Args:
        rows: The rows of :func:`run_bench_suite`.

    Returns:
        A header line and one line per row; names left-aligned, numbers right-aligned.
    """
    table = [list(_COLUMNS)] + [_cells(r) for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(_COLUMNS))]
    notes = ["note"] + [r.note for r in rows]
    lines = []
    for cells, note in zip(table, notes, strict=True):
        lines.append(f"{_aligned(cells, widths)}  {note}".rstrip())
    return "\n".join(lines)


def _aligned(cells: list[str], widths: list[int]) -> str:
    """Names left-aligned, numbers right-aligned."""
    return "  ".join(
        c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )
