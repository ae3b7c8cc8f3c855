"""SemanticKITTI-style label files scored against each other: ``label``'s LiDAR output against
SemanticKITTI or RELLIS-3D ground truth (``eval --format semantickitti``).

A sequence folder holds ``labels/NNNNNN.label`` (uint32, class in the low 16 bits); RELLIS-3D's
point labels sit in ``os1_cloud_node_semantickitti_label_id/`` instead. Scans are paired by the
stamps both folders list in ``stamps.txt`` when both have one, else by file name. The predicted
folder's ``semantic-kitti.yaml`` names its classes (``label`` writes it: 0 unlabelled, 1..N the
classes, N + 1 background); the ground truth's ids are named by an ontology: SemanticKITTI's,
RELLIS-3D's, or a semantic-kitti-api config file, and ``--class-map NAME=ID+ID`` maps a class to
ground-truth ids by hand. Ground-truth ids a class does not map are "other"; id 0 is not scored,
nor are points the prediction left unlabelled (no camera saw them), which are counted.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from otas_logs.config.label_ids import IGNORE_ID, NO_CLASS_ID
from otas_logs.errors import InputLogError, InputNotFoundError, UsageError
from otas_logs.eval.datasets import RELLIS_ONTOLOGY
from otas_logs.formats.semantic_kitti import read_label_file

__all__ = [
    "SEMANTIC_KITTI_ONTOLOGY",
    "LabelPairs",
    "class_lookup",
    "label_pairs",
    "ontology",
    "predicted_classes",
    "read_pairs",
]

SEMANTIC_KITTI_ONTOLOGY = {  # semantic-kitti.yaml's labels (0 unlabeled is not scored)
    1: "outlier", 10: "car", 11: "bicycle", 13: "bus", 15: "motorcycle", 16: "on-rails", 18: "truck",
    20: "other-vehicle", 30: "person", 31: "bicyclist", 32: "motorcyclist", 40: "road", 44: "parking",
    48: "sidewalk", 49: "other-ground", 50: "building", 51: "fence", 52: "other-structure",
    60: "lane-marking", 70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign",
    99: "other-object", 252: "moving-car", 253: "moving-bicyclist", 254: "moving-person",
    255: "moving-motorcyclist", 256: "moving-on-rails", 257: "moving-bus", 258: "moving-truck",
    259: "moving-other-vehicle",
}  # fmt: skip
_LABEL_FOLDERS = ("labels", "os1_cloud_node_semantickitti_label_id")


@dataclass(frozen=True)
class LabelPairs:
    """Predicted and ground-truth label files of the same scans, and the predicted class names."""

    class_names: tuple[str, ...]  # the prediction's classes 1..N
    pairs: tuple[tuple[Path, Path], ...]
    unmatched: int  # predicted scans without ground truth


def _yaml(path: Path) -> dict:
    import yaml  # type: ignore[import-untyped]  # noqa: PLC0415

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise InputLogError(f"{path}: cannot read it as YAML ({str(err).splitlines()[0]})") from err
    if not isinstance(data, dict) or not isinstance(data.get("labels"), dict):
        raise InputLogError(f"{path}: no 'labels' table (id: name), as semantic-kitti-api's config has")
    return data


def ontology(name: str) -> dict[int, str]:
    """``semantickitti``, ``rellis`` or a semantic-kitti-api config file: ground-truth id -> name."""
    if name == "semantickitti":
        return dict(SEMANTIC_KITTI_ONTOLOGY)
    if name == "rellis":
        return dict(RELLIS_ONTOLOGY)
    path = Path(name)
    if not path.is_file():
        raise UsageError(f"`ontology` {name}: not semantickitti, rellis, or a YAML file")
    labels = _yaml(path)["labels"]
    try:
        return {int(k): str(v) for k, v in labels.items() if int(k) != 0}
    except (TypeError, ValueError) as err:
        raise InputLogError(f"{path}: labels must map integer ids to names") from err


def _label_folder(root: Path) -> Path:
    for name in _LABEL_FOLDERS:
        if (root / name).is_dir():
            return root / name
    raise InputNotFoundError(f"{root}: no labels/ (or os1_cloud_node_semantickitti_label_id/) folder")


def _stamps(root: Path, files: list[Path]) -> list[int] | None:
    path = root / "stamps.txt"
    if not path.is_file():
        return None
    try:
        stamps = [int(line) for line in path.read_text(encoding="utf-8").split()]
    except ValueError as err:
        raise InputLogError(f"{path}: not one integer stamp (ns) per line") from err
    if len(stamps) != len(files):
        raise InputLogError(f"{path}: {len(stamps)} stamps for {len(files)} label files")
    return stamps


def label_pairs(predicted: Path, truth: Path) -> LabelPairs:
    """The scans of ``predicted`` (a ``label`` LiDAR folder) and their ground truth in ``truth``."""
    config = predicted / "semantic-kitti.yaml"
    if not config.is_file():
        raise InputNotFoundError(f"{predicted}: no semantic-kitti.yaml (not a `label` LiDAR folder)")
    names = _yaml(config)["labels"]
    count = len(names) - 2  # less unlabelled and background
    class_names = tuple(str(names[i]) for i in range(1, count + 1))
    ours = sorted(_label_folder(predicted).glob("*.label"))
    theirs = sorted(_label_folder(truth).glob("*.label"))
    our_stamps, their_stamps = _stamps(predicted, ours), _stamps(truth, theirs)
    if our_stamps is not None and their_stamps is not None:
        by_stamp = dict(zip(their_stamps, theirs, strict=True))
        pairs = [(p, by_stamp[s]) for p, s in zip(ours, our_stamps, strict=True) if s in by_stamp]
    else:
        by_name = {p.name: p for p in theirs}
        pairs = [(p, by_name[p.name]) for p in ours if p.name in by_name]
    if not pairs:
        raise InputLogError(
            f"{predicted}: no scan has ground truth in {truth} (paired by stamps.txt or name)"
        )
    return LabelPairs(class_names, tuple(pairs), len(ours) - len(pairs))


def class_lookup(
    class_names: Sequence[str], ids: Mapping[int, str], class_map: Mapping[str, Sequence[int]]
) -> np.ndarray:
    """(65536,) ground-truth id -> class index (by name, or ``class_map``), C for other ids, and
    the ignore id for 0 (unlabelled)."""
    lookup = np.full(1 << 16, len(class_names), dtype=np.uint8)
    lookup[0] = IGNORE_ID
    by_name = {name.lower(): i for i, name in ids.items()}
    for index, name in enumerate(class_names):
        mapped = class_map.get(name)
        if mapped is None:
            if name.lower() not in by_name:
                known = ", ".join(sorted(set(ids.values())))
                raise UsageError(
                    f"class {name!r} is not in the ground truth's classes ({known}): map it with "
                    f"`class_map` {name}=ID"
                )
            mapped = [by_name[name.lower()]]
        for i in mapped:
            lookup[i] = index
    return lookup


def predicted_classes(labels: np.ndarray, classes: int) -> np.ndarray:
    """A ``label`` file's ids as class indices: background -> none, 0 (unseen) -> not scored."""
    out = np.where((labels >= 1) & (labels <= classes), labels.astype(np.int64) - 1, NO_CLASS_ID)
    return np.where(labels == 0, IGNORE_ID, out).astype(np.uint8)


def read_pairs(pairs: LabelPairs) -> Iterator[tuple[Path, np.ndarray, np.ndarray]]:
    """Each pair's predicted and ground-truth ids, checked to cover the same points."""
    for ours, theirs in pairs.pairs:
        predicted, truth = read_label_file(ours), read_label_file(theirs)
        if len(predicted) != len(truth):
            raise InputLogError(f"{ours}: {len(predicted)} points, its ground truth {theirs} {len(truth)}")
        yield ours, predicted, truth
