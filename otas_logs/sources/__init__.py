"""Log sources: format detection, log summaries and the readers of every container."""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported on first use (start-up reads no log)
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "detect": ("LogFormat", "detect_log_format"),
        "inspect": ("format_summary", "inspect_log"),
        "summary": ("LogSummary", "TopicSummary"),
    },
)
