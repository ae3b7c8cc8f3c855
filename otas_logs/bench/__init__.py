"""Benchmarks behind ``otas-logs bench``: targets are measured here, never in timed tests."""

from __future__ import annotations

from typing import TYPE_CHECKING

from otas_logs._lazy import lazy_exports

if TYPE_CHECKING:  # the names as the type checker sees them; imported on first use
    from otas_logs.bench.map_bench import format_map_bench as format_map_bench
    from otas_logs.bench.map_bench import run_map_bench as run_map_bench
    from otas_logs.bench.model_bench import format_bench as format_bench
    from otas_logs.bench.model_bench import run_model_bench as run_model_bench
    from otas_logs.bench.precision_bench import compare_precisions as compare_precisions
    from otas_logs.bench.precision_bench import format_precision_bench as format_precision_bench
    from otas_logs.bench.prompt_bench import format_prompt_bench as format_prompt_bench
    from otas_logs.bench.prompt_bench import run_prompt_bench as run_prompt_bench
    from otas_logs.bench.reader_bench import run_reader_bench as run_reader_bench
    from otas_logs.bench.reader_bench import write_bench_log as write_bench_log
    from otas_logs.bench.suite import format_suite as format_suite
    from otas_logs.bench.suite import run_bench_suite as run_bench_suite

# name -> the module that defines it (imported when the name is first used: they load torch)
_EXPORTS = {
    "run_model_bench": "otas_logs.bench.model_bench",
    "format_bench": "otas_logs.bench.model_bench",
    "run_map_bench": "otas_logs.bench.map_bench",
    "format_map_bench": "otas_logs.bench.map_bench",
    "run_prompt_bench": "otas_logs.bench.prompt_bench",
    "format_prompt_bench": "otas_logs.bench.prompt_bench",
    "run_reader_bench": "otas_logs.bench.reader_bench",
    "write_bench_log": "otas_logs.bench.reader_bench",
    "compare_precisions": "otas_logs.bench.precision_bench",
    "format_precision_bench": "otas_logs.bench.precision_bench",
    "run_bench_suite": "otas_logs.bench.suite",
    "format_suite": "otas_logs.bench.suite",
}
__all__ = [
    "compare_precisions",
    "format_bench",
    "format_map_bench",
    "format_precision_bench",
    "format_prompt_bench",
    "format_suite",
    "run_bench_suite",
    "run_map_bench",
    "run_model_bench",
    "run_prompt_bench",
    "run_reader_bench",
    "write_bench_log",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
