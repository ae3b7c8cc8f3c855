"""``otas-logs info``: summarise any log, as text or JSON."""

from __future__ import annotations

import datetime as dt

from otas_logs.sources.detect import LogFormat
from otas_logs.sources.log_input import LogLike, as_log_input
from otas_logs.sources.summary import LogSummary, merge_summaries
from otas_logs.storage.urls import Location, local_path
from otas_logs.terminal import printable

__all__ = ["format_summary", "inspect_log"]


def inspect_log(log: LogLike) -> LogSummary:
    """Summarise a log (MCAP, ROS 1 bag, ROS 2 bag folder or .db3), or the parts of a split one.

    Args:
        log: A path, or the parts of one split recording (merged into one summary).

    Returns:
        The summary: topics with types, counts and rates, the log's time span.

    Raises:
        UsageError: When no path is given or a part is named twice (see :func:`as_log_input`).
        InputNotFoundError: When a path does not exist.
        InputLogError: When a log cannot be read or the parts differ in format.
        SchemaError: When a topic has different types in two parts.
    """
    source = as_log_input(log)
    summaries = [_inspect_part(p, source.format) for p in source.parts]
    return summaries[0] if not source.is_split else merge_summaries(str(source), summaries)


def _inspect_part(path: Location, fmt: LogFormat) -> LogSummary:
    if fmt is LogFormat.MCAP:
        from otas_logs.sources.mcap_scan import scan_mcap  # noqa: PLC0415 - import only what is read

        return scan_mcap(path)
    from otas_logs.sources.rosbags_scan import scan_rosbags  # noqa: PLC0415

    return scan_rosbags(local_path(path), fmt)


def _utc(stamp_ns: int) -> str:
    moment = dt.datetime.fromtimestamp(stamp_ns // 1_000_000_000, tz=dt.timezone.utc)
    return f"{moment:%Y-%m-%d %H:%M:%S}.{stamp_ns % 1_000_000_000:09d} UTC"


def format_summary(summary: LogSummary) -> str:
    """A human-readable multi-line report; names from the log have their control characters escaped
    (an escape sequence in a topic name must not reach the terminal).

    Args:
        summary: The log's summary (from :func:`inspect_log`).

    Returns:
        The report, without a final newline.
    """
    profile = f"profile {summary.profile or '(none)'}"
    details = ", ".join(
        x for x in (profile, summary.library, "indexed" if summary.indexed else "not indexed") if x
    )
    lines = [f"path:      {printable(summary.path)}", f"format:    {summary.format} ({printable(details)})"]
    if summary.parts:
        lines.append(f"parts:     {len(summary.parts)} files read as one log, merged in log-time order")
    if summary.start_ns is not None and summary.end_ns is not None:
        span = (summary.end_ns - summary.start_ns) / 1e9
        lines.append(f"messages:  {summary.message_count} over {span:.3f} s")
        lines.append(f"start:     {_utc(summary.start_ns)}  ({summary.start_ns} ns)")
        lines.append(f"end:       {_utc(summary.end_ns)}  ({summary.end_ns} ns)")
    else:
        lines.append(f"messages:  {summary.message_count}")
    lines.append(f"topics:    {len(summary.topics)}")
    rows = [(printable(t.topic), printable(t.type or "(no schema)"), t) for t in summary.topics]
    if rows:
        width = max(len(topic) for topic, _, _ in rows)
        type_width = max(len(kind) for _, kind, _ in rows)
        for topic, kind, t in rows:
            rate = f"{t.rate_hz:8.2f} Hz" if t.rate_hz is not None else "       - Hz"
            lines.append(f"  {topic:<{width}}  {kind:<{type_width}}  {t.count:>8}  {rate}")
    if summary.attachments:
        lines.append(f"attachments: {printable(', '.join(summary.attachments))}")
    if summary.metadata:
        lines.append(f"metadata:  {printable(', '.join(summary.metadata))}")
    poses = summary.candidates.pose
    lines.append(f"poses:     {printable(', '.join(poses)) if poses else '(none found)'}")
    for warning in summary.warnings:
        lines.append(f"warning:   {printable(warning)}")
    return "\n".join(lines)
