"""Provenance of an output: software, preset and every effective parameter, prompts, models,
weights, input file and its summary. Stored as MCAP metadata (flat strings) and in the recording."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from otas_logs.config.bounded import parse_json
from otas_logs.config.preset import Preset
from otas_logs.errors import InputLogError, described
from otas_logs.models.build import EncoderSet, software_version
from otas_logs.models.weights import RANDOM_WEIGHTS_WARNING
from otas_logs.sources.log_input import LogInput
from otas_logs.sources.mcap_chunks import require_summary
from otas_logs.stages.prompting import PromptSet

__all__ = [
    "PROVENANCE_RECORD",
    "build_provenance",
    "metadata_record",
    "read_provenance",
    "run_provenance",
    "stored_reader_topics",
    "topic_roles",
]

# the MCAP metadata record every otas-logs output carries
PROVENANCE_RECORD = "otas_provenance"


def run_provenance(
    *, command: str, preset: Preset, prompts: PromptSet | None, random_weights: bool
) -> dict[str, Any]:
    """What every output records about the run that made it."""
    out: dict[str, Any] = {
        "software": "otas-logs",
        "software_version": software_version(),
        "command": command,
        "preset": preset.name,
        "preset_config": preset.to_dict(),
        "prompts": prompts.to_dict() if prompts is not None else None,
    }
    if random_weights:
        out["warning"] = RANDOM_WEIGHTS_WARNING.removeprefix("warning: ")
    return out


def build_provenance(
    *,
    command: str,
    preset: Preset,
    encoders: EncoderSet,
    prompts: PromptSet | None,
    input_path: Path | LogInput,
    input_summary: dict[str, Any] | None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """An annotation run: the run, the models and weights, the input."""
    return {
        **run_provenance(
            command=command, preset=preset, prompts=prompts, random_weights=encoders.weights.is_random
        ),
        **encoders.provenance(),
        **_input_names(input_path),
        "input_summary": input_summary,
        **(extra or {}),
    }


def _input_names(log: Path | LogInput) -> dict[str, Any]:
    if isinstance(log, Path):
        return {"input_file": log.name, "input_path": str(log)}
    names: dict[str, Any] = {"input_file": log.path.name, "input_path": str(log.path)}
    if log.is_split:  # a split recording: every part, in the order given
        names["input_parts"] = [str(p) for p in log.parts]
    return names


def metadata_record(provenance: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata values must be strings: scalars as text, the rest as JSON."""
    return {
        k: v if isinstance(v, str) else json.dumps(v, default=str, sort_keys=True)
        for k, v in provenance.items()
    }


def read_provenance(path: Path) -> dict[str, Any]:
    """The ``otas_provenance`` record of an otas-logs MCAP, JSON values decoded (bounded in size
    and depth: a record is input like any other; a text that is not JSON stays a string). What a
    command relies on is read through the typed accessors below, which name the key when its
    value has the wrong shape."""
    for record in require_summary(path).metadata:
        if record.name == PROVENANCE_RECORD:
            return {k: _maybe_json(v, f"{path}: provenance {k!r}") for k, v in record.metadata.items()}
    raise InputLogError(f"{path}: not an otas-logs annotated MCAP (no {PROVENANCE_RECORD} metadata)")


def _maybe_json(value: str, source: str) -> object:
    try:
        return parse_json(value, source)
    except ValueError:
        return value


def stored_reader_topics(provenance: Mapping[str, Any], path: Path) -> dict[str, str | None]:
    """The topics the run that made ``path`` read (``reader_topics``: role -> topic or null)."""
    return topic_roles(provenance.get("reader_topics"), path, "'reader_topics'")


def topic_roles(value: object, path: Path, where: str) -> dict[str, str | None]:
    """A provenance record of roles and the topics read for them (``where``: the record, for
    the error); None is no record."""
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(
        isinstance(k, str) and (v is None or isinstance(v, str)) for k, v in value.items()
    ):
        raise InputLogError(
            f"{path}: provenance {where} must map roles to topic names, got {described(value)}"
        )
    return dict(value)
