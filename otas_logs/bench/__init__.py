"""Benchmarks behind ``otas-logs bench``: targets are measured here, never in timed tests."""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported when a name is first used (these modules load torch)
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "model_bench": ("run_model_bench", "format_bench"),
        "map_bench": ("run_map_bench", "format_map_bench"),
        "prompt_bench": ("run_prompt_bench", "format_prompt_bench"),
        "reader_bench": ("run_reader_bench", "write_bench_log"),
        "precision_bench": ("compare_precisions", "format_precision_bench"),
        "suite": ("run_bench_suite", "format_suite"),
        "storage_bench": ("run_storage_bench", "format_storage_bench"),
    },
)
