"""Evaluation: datasets with ground truth (protocols), metrics, reports."""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported when a name is first used (these modules load torch)
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "datasets": ("EvalProtocol", "orfd_protocol", "rellis_protocol", "log_protocol", "log_classes"),
        "report": ("EvalRun", "markdown_report"),
    },
)
