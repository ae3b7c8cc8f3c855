"""TOML and JSON parsed with bounds: what a file or a stored record holds is input, and neither
parser bounds it. A file of thousands of nested arrays ends both in ``RecursionError``; a
hundred-megabyte file is parsed in full before any limit on what it holds is met.

Every parse here bounds the text's size before parsing and the nesting depth of the result, and
fails with one :class:`PipelineConfigError` (files the user wrote) or :class:`InputLogError`
(records read back from a log) naming where the text came from.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import tomllib

from otas_logs.errors import InputLogError, InputNotFoundError, OtasError, PipelineConfigError

__all__ = [
    "MAX_CONFIG_BYTES",
    "MAX_DEPTH",
    "MAX_RECORD_BYTES",
    "check_depth",
    "parse_json",
    "parse_toml",
    "read_config_text",
]

MAX_CONFIG_BYTES = 1 << 20  # a preset or classes file: MAX_PROMPTS prompts of a CLIP context each fit
MAX_RECORD_BYTES = 16 << 20  # one stored JSON value (a provenance entry, a job state)
MAX_DEPTH = 32  # tables and arrays in tables: presets use three levels, provenance five


def read_config_text(path: Path, what: str) -> str:
    """The text of a config file (``what``: "classes file", "preset file"), size-checked before
    it is read."""
    if not path.is_file():
        raise InputNotFoundError(f"{path}: {what} not found")
    size = path.stat().st_size
    if size > MAX_CONFIG_BYTES:
        raise PipelineConfigError(
            f"{path}: {what} of {size} bytes; at most {MAX_CONFIG_BYTES} (a {what} is a few kilobytes)"
        )
    try:
        return path.read_bytes()[: MAX_CONFIG_BYTES + 1].decode("utf-8")
    except UnicodeDecodeError as err:
        raise PipelineConfigError(f"{path}: not valid TOML: {err}") from err


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """A TOML document (``source`` names it in errors: a file, ``--set KEY=VALUE``)."""
    if len(text) > MAX_CONFIG_BYTES:
        raise PipelineConfigError(f"{source}: {len(text)} characters of TOML; at most {MAX_CONFIG_BYTES}")
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise PipelineConfigError(f"{source}: not valid TOML: {err}") from err
    except RecursionError as err:
        raise PipelineConfigError(f"{source}: nested more than {MAX_DEPTH} levels deep") from err
    _check_depth(table, source, PipelineConfigError)
    return table


def parse_json(text: str, source: str) -> Any:
    """A JSON value read back from a file or a log (``source`` names it and its key). Text that is
    not JSON raises ``ValueError`` (``json.JSONDecodeError``): whether that is an error is the
    caller's to say."""
    if len(text) > MAX_RECORD_BYTES:
        raise InputLogError(f"{source}: {len(text)} characters of JSON; at most {MAX_RECORD_BYTES}")
    try:
        value = json.loads(text)
    except RecursionError as err:
        raise InputLogError(f"{source}: nested more than {MAX_DEPTH} levels deep") from err
    _check_depth(value, source, InputLogError)
    return value


def check_depth(value: Any, source: str) -> None:
    """Refuse a parsed value nested deeper than :data:`MAX_DEPTH` (InputLogError)."""
    _check_depth(value, source, InputLogError)


def _check_depth(value: Any, source: str, error: type[OtasError]) -> None:
    # iterative: a recursive walk would meet the RecursionError it is here to prevent
    pending = [(value, 0)]
    while pending:
        node, depth = pending.pop()
        if depth > MAX_DEPTH:
            raise error(f"{source}: nested more than {MAX_DEPTH} levels deep")
        if isinstance(node, dict):
            pending.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list):
            pending.extend((v, depth + 1) for v in node)
