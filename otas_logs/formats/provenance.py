"""Provenance of an output: software, preset and every effective parameter, prompts, models,
weights, input file and its summary. Stored as MCAP metadata (flat strings) and in the recording.

:class:`Provenance` is the record both ways: built by the run that writes an output, read back (a
record is input) by the commands that take the output in. It is versioned (``provenance_version``;
records written before it was added are version 0) and reads older records, which lack keys, as
they are; a key whose value has the wrong type is one line naming the file and the key.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from otas_logs.config.bounded import parse_json
from otas_logs.config.preset import Preset
from otas_logs.errors import InputLogError, described
from otas_logs.models.build import EncoderSet, software_version
from otas_logs.models.weights import RANDOM_WEIGHTS_WARNING
from otas_logs.sources.log_input import LogInput
from otas_logs.sources.mcap_chunks import SummaryRecords, require_summary
from otas_logs.stages.prompting import PromptSet
from otas_logs.storage.urls import Location

__all__ = [
    "PROVENANCE_RECORD",
    "PROVENANCE_VERSION",
    "Provenance",
    "build_provenance",
    "read_provenance",
    "run_provenance",
    "stored_reader_topics",
    "topic_roles",
]

# the MCAP metadata record every otas-logs output carries
PROVENANCE_RECORD = "otas_provenance"
PROVENANCE_VERSION = 1  # 1: the version key itself; records without it are 0

# the keys with one plain type, checked when a record is read (the nested records - cameras,
# reader topics, preset, weights, map - are checked by the code that reads them, with their shape)
_TEXT_KEYS = (
    "software",
    "software_version",
    "command",
    "preset",
    "warning",
    "input_file",
    "input_path",
    "vision_model",
    "language_model",
    "refiner_model",
    "device",
    "precision",
)


@dataclass(frozen=True, eq=False)
class Provenance(Mapping[str, Any]):
    """What made an output: a read-only mapping of its keys (JSON values), with typed accessors.

    ``source`` is the file a record was read from (None for one being written): messages about the
    record name it."""

    record: Mapping[str, Any]  # held as a read-only copy
    source: Location | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "record", MappingProxyType(dict(self.record)))
        self._check_types()

    def __getitem__(self, key: str) -> Any:
        return self.record[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.record)

    def __len__(self) -> int:
        return len(self.record)

    @property
    def version(self) -> int:
        return int(self.record.get("provenance_version", 0))

    @property
    def command(self) -> str | None:
        return self.record.get("command")

    @property
    def random_weights(self) -> bool:
        """Whether random weights made the output (or any output it was made from)."""
        return bool(self.record.get("random_weights"))

    @property
    def where(self) -> str:
        return str(self.source) if self.source is not None else "provenance"

    def with_fields(self, **values: Any) -> Provenance:
        """This record with ``values`` added or replaced."""
        return Provenance({**self.record, **values}, self.source)

    def as_dict(self) -> dict[str, Any]:
        """A plain copy, nested records included (for JSON)."""
        return json.loads(json.dumps(dict(self.record), default=_json_default))

    def to_metadata(self) -> dict[str, str]:
        """The MCAP metadata record: values must be strings, so scalars as text, the rest as JSON."""
        return {
            k: v if isinstance(v, str) else json.dumps(v, default=_json_default, sort_keys=True)
            for k, v in self.record.items()
        }

    @classmethod
    def from_metadata(cls, values: Mapping[str, str], source: Location) -> Provenance:
        """A record read back from MCAP metadata: JSON values decoded (bounded in size and depth; a
        text that is not JSON stays a string), the plain keys' types checked."""
        return cls({k: _maybe_json(v, f"{source}: provenance {k!r}") for k, v in values.items()}, source)

    def _check_types(self) -> None:
        version = self.record.get("provenance_version", 0)
        if not isinstance(version, int) or isinstance(version, bool) or version < 0:
            raise InputLogError(
                f"{self.where}: provenance 'provenance_version' must be a count, got {described(version)}"
            )
        if version > PROVENANCE_VERSION:
            raise InputLogError(
                f"{self.where}: provenance version {version} is newer than this otas-logs reads "
                f"({PROVENANCE_VERSION}): update otas-logs"
            )
        for key in _TEXT_KEYS:
            value = self.record.get(key)
            if value is not None and not isinstance(value, str):
                raise InputLogError(f"{self.where}: provenance {key!r} must be text, got {described(value)}")
        flag = self.record.get("random_weights")
        if flag is not None and not isinstance(flag, bool):
            raise InputLogError(
                f"{self.where}: provenance 'random_weights' must be true or false, got {described(flag)}"
            )


def _json_default(value: object) -> object:
    return dict(value) if isinstance(value, Mapping) else str(value)


def run_provenance(
    *, command: str, preset: Preset, prompts: PromptSet | None, random_weights: bool
) -> dict[str, Any]:
    """What every output records about the run that made it."""
    out: dict[str, Any] = {
        "provenance_version": PROVENANCE_VERSION,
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
) -> Provenance:
    """An annotation run: the run, the models and weights, the input."""
    return Provenance(
        {
            **run_provenance(
                command=command, preset=preset, prompts=prompts, random_weights=encoders.weights.is_random
            ),
            **encoders.provenance(),
            **_input_names(input_path),
            "input_summary": input_summary,
            **(extra or {}),
        }
    )


def _input_names(log: Path | LogInput) -> dict[str, Any]:
    if isinstance(log, Path):
        return {"input_file": log.name, "input_path": str(log)}
    names: dict[str, Any] = {"input_file": log.path.name, "input_path": str(log.path)}
    if log.is_split:  # a split recording: every part, in the order given
        names["input_parts"] = [str(p) for p in log.parts]
    return names


def read_provenance(path: Location, *, summary: SummaryRecords | None = None) -> Provenance:
    """The ``otas_provenance`` record of an otas-logs MCAP (see :meth:`Provenance.from_metadata`).

    What a command relies on is read through typed accessors, which name the key when its value has
    the wrong shape.

    Args:
        path: The MCAP (an annotated log, a map).
        summary: Its summary when the caller has read it already (else it is read here).

    Returns:
        The record, with ``path`` as its source.

    Raises:
        InputNotFoundError: ``path`` does not exist.
        InputLogError: It cannot be read, has no summary section or no ``otas_provenance`` record,
            or a plain key of the record has the wrong type or its version is newer than this
            otas-logs reads.
    """
    for record in (summary or require_summary(path)).metadata:
        if record.name == PROVENANCE_RECORD:
            return Provenance.from_metadata(record.metadata, path)
    raise InputLogError(f"{path}: not an otas-logs annotated MCAP (no {PROVENANCE_RECORD} metadata)")


def _maybe_json(value: str, source: str) -> object:
    try:
        return parse_json(value, source)
    except ValueError:
        return value


def stored_reader_topics(provenance: Mapping[str, Any], path: Location) -> dict[str, str | None]:
    """The topics the run that made ``path`` read (``reader_topics``: role -> topic or null)."""
    return topic_roles(provenance.get("reader_topics"), path, "'reader_topics'")


def topic_roles(value: object, path: Location, where: str) -> dict[str, str | None]:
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
