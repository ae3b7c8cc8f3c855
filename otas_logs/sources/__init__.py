"""Log sources: format detection and log summaries (the frame reader lands here too)."""

from __future__ import annotations

from otas_logs.sources.detect import LogFormat as LogFormat
from otas_logs.sources.detect import detect_log_format as detect_log_format
from otas_logs.sources.inspect import format_summary as format_summary
from otas_logs.sources.inspect import inspect_log as inspect_log
from otas_logs.sources.summary import LogSummary as LogSummary
from otas_logs.sources.summary import TopicSummary as TopicSummary

__all__ = ["LogFormat", "LogSummary", "TopicSummary", "detect_log_format", "format_summary", "inspect_log"]
