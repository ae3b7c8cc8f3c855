"""``--classes FILE``: named classes for multi-class labels (shared by annotate, label and eval).

```toml
negatives = ["sky", "object"]      # optional, shared by all classes
[[class]]
name = "road"
prompts = ["road", "gravel"]
negatives = ["grass"]              # optional, added to the shared ones
threshold = 0.5                    # optional, else the preset's
color = [128, 128, 128]            # optional, else a fixed palette
```
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from otas_logs.config.bounded import parse_toml, read_config_text
from otas_logs.config.label_ids import MAX_CLASSES
from otas_logs.config.preset import ClassSpec, validate_classes
from otas_logs.config.strict import from_table
from otas_logs.errors import PipelineConfigError

__all__ = ["ClassesFile", "load_classes"]


@dataclass(frozen=True)
class ClassesFile:
    path: Path
    negatives: tuple[str, ...]
    classes: tuple[ClassSpec, ...]


def load_classes(path: str | Path) -> ClassesFile:
    """Read a classes file (the TOML format above) strictly: unknown keys and bad values are errors.

    Args:
        path: The classes file (TOML).

    Returns:
        The shared negatives and the classes, in file order.

    Raises:
        InputNotFoundError: When ``path`` is not a file.
        PipelineConfigError: When the file is too large or not TOML, has an unknown key or a value of
            the wrong type, has no ``[[class]]`` table, or its classes are invalid (empty or duplicate
            names, no prompts, a non-finite threshold, a colour that is not RGB, more than
            ``MAX_CLASSES`` classes or ``MAX_PROMPTS`` distinct prompts).
    """
    path = Path(path)
    table = parse_toml(read_config_text(path, "classes file"), str(path))

    def origin(_key: str) -> str:
        return str(path)

    unknown = sorted(set(table) - {"negatives", "class"})
    if unknown:
        raise PipelineConfigError(f"{path}: unknown key {unknown[0]!r} (known: class, negatives)")
    negatives = table.get("negatives", [])
    if not isinstance(negatives, list) or not all(isinstance(n, str) for n in negatives):
        raise PipelineConfigError(f"{path}: negatives must be a list of strings, got {negatives!r}")
    entries = table.get("class", [])
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise PipelineConfigError(f"{path}: needs at least one [[class]] table with name and prompts")
    if len(entries) > MAX_CLASSES:  # before converting each: the limit is met at once
        raise PipelineConfigError(
            f"{path}: class has {len(entries)} classes; labels are uint8, at most {MAX_CLASSES}"
        )
    classes = tuple(from_table(ClassSpec, e, origin, f"class[{i}].") for i, e in enumerate(entries))
    validate_classes(classes, origin, "class")
    return ClassesFile(path=path, negatives=tuple(negatives), classes=classes)
