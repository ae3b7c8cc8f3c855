"""What the ``tune`` page edits, and how it is saved: shared negatives and named classes, read from
the page's JSON under the rules a ``--classes`` file is held to, written as such a file."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from otas_logs.config.preset import ClassSpec, Preset, validate_classes
from otas_logs.errors import PipelineConfigError, UsageError
from otas_logs.stages.prompting import PALETTE
from otas_logs.writers.atomic import atomic_output, check_job_outputs

__all__ = [
    "TuneState",
    "classes_toml",
    "save_classes",
    "state_from_json",
    "state_from_provenance",
    "state_to_json",
]


@dataclass(frozen=True)
class TuneState:
    """What the page edits: shared negatives and named classes (the keys of a ``--classes`` file)."""

    negatives: tuple[str, ...]
    classes: tuple[ClassSpec, ...]


def state_from_json(data: object) -> TuneState:
    """The page's JSON (``{"negatives": [...], "classes": [{name, prompts, negatives, threshold,
    color}]}``) as a state; classes without a prompt yet (being typed) are left out."""
    if not isinstance(data, dict):
        raise PipelineConfigError("expected a JSON object with negatives and classes")
    negatives = _strings(data.get("negatives", []), "negatives")
    entries = data.get("classes", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise PipelineConfigError("classes must be a list of objects")
    classes = []
    for i, entry in enumerate(entries):
        prompts = _strings(entry.get("prompts", []), f"class[{i}].prompts")
        if not prompts:
            continue
        threshold = entry.get("threshold")
        if threshold is not None and (isinstance(threshold, bool) or not isinstance(threshold, int | float)):
            raise PipelineConfigError(f"class[{i}].threshold must be a number, got {threshold!r}")
        color = entry.get("color")
        if color is not None and (
            not isinstance(color, list) or len(color) != 3 or not all(isinstance(c, int) for c in color)
        ):
            raise PipelineConfigError(f"class[{i}].color must be three integers 0..255, got {color!r}")
        name = str(entry.get("name") or "").strip() or prompts[0]
        classes.append(
            ClassSpec(
                name=name,
                prompts=prompts,
                negatives=_strings(entry.get("negatives", []), f"class[{i}].negatives"),
                threshold=None if threshold is None else float(threshold),
                color=None if color is None else tuple(color),
            )
        )
    if classes:  # the rules a --classes file is held to, so that what is saved loads
        validate_classes(tuple(classes), lambda _key: "the page's classes", "class")
    return TuneState(negatives, tuple(classes))


def state_from_provenance(prompts: object) -> TuneState:
    """The classes an annotated log was made with (its provenance's ``prompts``, a stored record:
    checked as the page's JSON is); negatives every class has become the shared ones. None or a
    record of another shape: no classes (the page starts with one empty class)."""
    if not isinstance(prompts, dict) or not isinstance(prompts.get("classes"), list):
        return TuneState((), ())
    entries = [c for c in prompts["classes"] if isinstance(c, dict)]
    negatives = [set(_strings(c.get("negative", []), "negative")) for c in entries]
    shared = set.intersection(*negatives) if negatives else set()
    first = _strings(entries[0].get("negative", []), "negative") if entries else ()
    page = {
        "negatives": [n for n in first if n in shared],
        "classes": [
            {
                "name": c.get("name"),
                "prompts": c.get("positive", []),
                "negatives": [n for n in _strings(c.get("negative", []), "negative") if n not in shared],
                "threshold": c.get("threshold"),
                "color": c.get("color"),
            }
            for c in entries
        ],
    }
    return state_from_json(page)


def state_to_json(state: TuneState) -> dict[str, object]:
    """The page's JSON of a state (what :func:`state_from_json` reads)."""
    return {
        "negatives": list(state.negatives),
        "classes": [
            {
                "name": c.name,
                "prompts": list(c.prompts),
                "negatives": list(c.negatives),
                "threshold": c.threshold,
                "color": None if c.color is None else list(c.color),
            }
            for c in state.classes
        ],
    }


def _strings(value: object, key: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise PipelineConfigError(f"{key} must be a list of strings, got {value!r}")
    return tuple(dict.fromkeys(v.strip() for v in value if v.strip()))  # in order, no repeats


def classes_toml(state: TuneState, preset: Preset) -> str:
    """``state`` as a ``--classes`` file (docs/annotate.md "Classes"); thresholds written out, so the
    file means the same under another preset."""

    if not state.classes:
        raise UsageError("nothing to save: add a class with at least one prompt")
    lines = ["# written by otas-logs tune", f"negatives = {_toml_list(state.negatives)}", ""]
    for i, c in enumerate(state.classes):
        threshold = preset.prompts.mode_threshold if c.threshold is None else c.threshold
        color = c.color if c.color is not None else PALETTE[i % len(PALETTE)]
        lines += [
            "[[class]]",
            f"name = {_toml_string(c.name)}",
            f"prompts = {_toml_list(c.prompts)}",
            f"negatives = {_toml_list(c.negatives)}",
            f"threshold = {float(threshold)!r}",
            f"color = [{', '.join(str(int(v)) for v in color)}]",
            "",
        ]
    return "\n".join(lines)


def _toml_string(text: str) -> str:
    # JSON's escapes are TOML basic-string escapes; DEL is the one character TOML wants escaped too
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_list(items: Sequence[str]) -> str:
    return "[" + ", ".join(_toml_string(t) for t in items) + "]"


def save_classes(
    state: TuneState, preset: Preset, out: Path, *, inputs: Sequence[Path] = (), overwrite: bool = False
) -> Path:
    """Write ``state`` to ``out`` as a ``--classes`` file, atomically; never over one of ``inputs``."""

    text = classes_toml(state, preset)
    check_job_outputs(list(inputs), [out], overwrite=overwrite)
    with atomic_output(out, overwrite=overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out
