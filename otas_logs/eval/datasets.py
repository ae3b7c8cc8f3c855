"""Evaluation datasets: frames with ground truth, and the protocol that scores them.

- ``orfd``: ``<root>/<split>/<seq>/image_data/<t>.png`` with ``gt_image/<t>_fillcolor.png``;
  traversable where the ground truth's blue channel exceeds 200 (ORFD's own loader), the rest
  not; the paper's prompts (gravel, road, dirt vs sky, grass, forest; threshold 0.5).
- ``rellis``: RELLIS-3D images ``<seq>/pylon_camera_node/*.jpg`` with id masks
  ``<seq>/pylon_camera_node_label_id/*.png`` (the split's ``.lst`` file when present); as in the
  paper's ablation, images are resized to 1024 x 1024 (OpenCV area) and the ids with nearest
  neighbour, and scored there; every ontology class prompted by its name, negative "thing",
  threshold 0.8; void is ignored; the traversability classes are reported.
- ``log``: a log with a ground-truth semantic image topic (mono8 class ids) and the log's
  ``semantic_classes`` metadata naming the ids; the classes come from ``--classes``, or else every
  class the metadata names is prompted by its name.
Ground truth is mapped to class indices 0..C-1 of the protocol, 255 where ignored.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from otas_logs.config.label_ids import IGNORE_ID, NO_CLASS_ID
from otas_logs.config.preset import PromptConfig
from otas_logs.errors import InputLogError, InputNotFoundError, UsageError
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader
from otas_logs.sources import images
from otas_logs.sources.messages import open_message_stream
from otas_logs.sources.raw_messages import mcap_extras
from otas_logs.stages.prompting import PALETTE, PromptClass, PromptSet, topic_safe

__all__ = [
    "RELLIS_INPUT_PX",
    "RELLIS_ONTOLOGY",
    "EvalProtocol",
    "EvalSample",
    "ground_truth_by_stamp",
    "log_class_lookup",
    "log_classes",
    "log_protocol",
    "orfd_protocol",
    "rellis_protocol",
]

RELLIS_ONTOLOGY = {  # RELLIS-3D image label ids (void, 0, is ignored)
    1: "dirt",
    3: "grass",
    4: "tree",
    5: "pole",
    6: "water",
    7: "sky",
    8: "vehicle",
    9: "object",
    10: "asphalt",
    12: "building",
    15: "log",
    17: "person",
    18: "fence",
    19: "bush",
    23: "concrete",
    27: "barrier",
    31: "puddle",
    33: "mud",
    34: "rubble",
}
RELLIS_REPORTED = ("dirt", "water", "asphalt", "bush", "mud", "rubble")
RELLIS_INPUT_PX = 1024  # the ablation's square input (CLIP then runs at its native 64 x 64 grid)


@dataclass(frozen=True)
class EvalSample:
    name: str  # the ground truth's path or the log's stamp, for errors and reports
    rgb: np.ndarray  # (H, W, 3) uint8
    truth: np.ndarray  # (H, W) uint8: class index of the protocol, 255 ignore
    camera: str = ""  # --format log with several cameras: the frame's camera


@dataclass(frozen=True)
class EvalProtocol:
    """What a dataset format scores: its classes, how predictions map to them, the prompts."""

    name: str
    class_names: tuple[str, ...]
    reported: tuple[str, ...]
    prompts: PromptSet
    samples: Iterator[EvalSample]
    # what the user should know (a camera with no ground truth, ...); the samples add to it
    notes: list[str] = field(default_factory=list)
    cameras: int = 1  # --format log: the cameras read (several: their frames batch together)

    def predicted_classes(self, labels: np.ndarray) -> np.ndarray:
        """OTAS labels (0 none, i + 1 prompt class i) -> protocol class indices (NO_CLASS_ID: none)."""
        if self.name == "orfd":  # one positive class: background is the "rest" class 0
            return (labels > 0).astype(np.uint8)
        return np.where(labels > 0, labels - 1, NO_CLASS_ID).astype(np.uint8)


def orfd_protocol(root: Path, split: str, config: PromptConfig | None = None) -> EvalProtocol:
    """The ORFD protocol: one class, traversable, against the rest, with the paper's prompts.

    Ground truth is traversable where its blue channel exceeds 200 (ORFD's own loader); the
    samples are read as they are iterated.

    Args:
        root: The dataset's root folder, holding ``<split>/<seq>/image_data/<t>.png``.
        split: The split's folder name under ``root``.
        config: The preset's prompt settings: only normalisation and mask upsampling are taken
            (the protocol fixes prompts and thresholds); None: the prompt set's defaults.

    Returns:
        The protocol, classes ``rest`` and ``traversable``.

    Raises:
        InputNotFoundError: When ``root/split`` is not a folder.
        InputLogError: When an image has no ground truth or the split has no images; while the
            samples are iterated, when a file is not a readable image or its ground truth's size
            differs from the image's.
    """
    folder = root / split
    if not folder.is_dir():
        raise InputNotFoundError(
            f"{folder}: no ORFD split {split!r} (expected <root>/{split}/<seq>/image_data)"
        )
    pairs = []
    for image in sorted(folder.glob("*/image_data/*.png")):
        truth = image.parent.parent / "gt_image" / f"{image.stem}_fillcolor.png"
        if not truth.exists():
            raise InputLogError(f"{truth}: missing ground truth for {image}")
        pairs.append((image, truth))
    if not pairs:
        raise InputLogError(f"{folder}: no images in */image_data/*.png")
    prompts = PromptSet(
        (
            PromptClass(
                "traversable", ("gravel", "road", "dirt"), ("sky", "grass", "forest"), 0.5, PALETTE[0]
            ),
        ),
        multi_class=False,
        **_normalisation(config),
    )

    def samples() -> Iterator[EvalSample]:
        for image, truth_path in pairs:
            rgb = _read_rgb(image)
            gt = _read_image(truth_path)
            blue = gt[..., 0] if gt.ndim == 3 else gt  # OpenCV is BGR: channel 0 is blue
            yield EvalSample(str(truth_path), rgb, _checked(truth_path, rgb, (blue > 200).astype(np.uint8)))

    return EvalProtocol("orfd", ("rest", "traversable"), ("traversable",), prompts, samples())


def rellis_protocol(root: Path, split: str, config: PromptConfig | None = None) -> EvalProtocol:
    """The RELLIS-3D protocol of the paper's ablation: every ontology class prompted by its name.

    Images and id masks are resized to ``RELLIS_INPUT_PX`` squared (area, nearest) and scored
    there; void is ignored; the traversability classes are reported. The samples are read as they
    are iterated.

    Args:
        root: The dataset's root folder, holding ``<seq>/pylon_camera_node/*.jpg`` and
            ``<seq>/pylon_camera_node_label_id/*.png``.
        split: The split whose ``<split>.lst`` (in ``root`` or its ``split/`` folder) lists the
            image and label pairs; without one, every image under ``root`` is read.
        config: The preset's prompt settings: only normalisation and mask upsampling are taken
            (the protocol fixes prompts and thresholds); None: the prompt set's defaults.

    Returns:
        The protocol, one class per ``RELLIS_ONTOLOGY`` entry.

    Raises:
        InputLogError: When the list file has a malformed line, there are no images, or a listed
            file is missing; while the samples are iterated, when a file is not a readable image,
            an id mask is not single-channel, or its size differs from the image's.
    """
    pairs = _rellis_pairs(root, split)
    names = tuple(RELLIS_ONTOLOGY.values())
    lookup = np.full(256, IGNORE_ID, dtype=np.uint8)
    for index, class_id in enumerate(RELLIS_ONTOLOGY):
        lookup[class_id] = index
    classes = tuple(
        PromptClass(n, (n,), ("thing",), 0.8, PALETTE[i % len(PALETTE)]) for i, n in enumerate(names)
    )
    prompts = PromptSet(classes, multi_class=True, **_normalisation(config))

    def samples() -> Iterator[EvalSample]:
        for image, truth_path in pairs:
            rgb, ids = _read_rgb(image), _read_image(truth_path)
            if ids.ndim != 2:
                raise InputLogError(f"{truth_path}: expected a single-channel id mask, got shape {ids.shape}")
            truth = _checked(truth_path, rgb, lookup[ids])
            yield EvalSample(str(truth_path), *_square(rgb, truth, RELLIS_INPUT_PX))

    return EvalProtocol("rellis", names, RELLIS_REPORTED, prompts, samples())


def _square(rgb: np.ndarray, truth: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Both resized (squashed) to size x size: the image by area averaging, the classes by nearest."""
    import cv2  # noqa: PLC0415

    return (
        cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA),
        cv2.resize(truth, (size, size), interpolation=cv2.INTER_NEAREST),
    )


def _normalisation(config: PromptConfig | None) -> dict:
    """The protocols fix prompts and thresholds (the paper's); normalisation and the mask
    upsampling rule follow the preset."""
    if config is None:
        return {}
    return {
        "normalization": config.normalization,
        "min_range": config.min_range,
        "upsampling": config.mask_upsampling,
    }


def _rellis_pairs(root: Path, split: str) -> list[tuple[Path, Path]]:
    for lst in (root / f"{split}.lst", root / "split" / f"{split}.lst"):
        if lst.exists():
            pairs = []
            for line in lst.read_text().splitlines():
                parts = line.split()
                if len(parts) != 2:
                    raise InputLogError(f"{lst}: expected 'image label' per line, got {line!r}")
                pairs.append((root / parts[0], root / parts[1]))
            break
    else:
        images = sorted(root.glob("*/pylon_camera_node/*.jpg"))
        pairs = [(i, i.parent.parent / "pylon_camera_node_label_id" / f"{i.stem}.png") for i in images]
    if not pairs:
        raise InputLogError(f"{root}: no RELLIS-3D images (*/pylon_camera_node/*.jpg or {split}.lst)")
    for image, truth in pairs:
        for path in (image, truth):
            if not path.exists():
                raise InputLogError(f"{path}: missing (listed for {image.name})")
    return pairs


def log_protocol(
    path: Path,
    prompts: PromptSet | None,
    gt_topics: str | Sequence[str],
    config: PromptConfig | None = None,
    camera: str | None = None,
) -> EvalProtocol:
    """The protocol of a log with a ground-truth semantic image topic (mono8 class ids).

    A frame is scored when a ground-truth image has its header stamp; ids are mapped to classes
    through the log's ``semantic_classes`` metadata, and ids no prompt class names to ``other``.

    Args:
        path: The log.
        prompts: The classes to prompt and score; None: every class of the log's metadata (see
            :func:`log_classes`).
        gt_topics: The ground-truth topic, or several (one per camera, ``CAMERA=TOPIC`` pairs
            them by name, see :func:`pair_ground_truth`).
        config: The preset's prompt settings, used when ``prompts`` is None.
        camera: The reader's ``camera`` option (``all``: every camera, each scored against its
            own ground-truth topic); None: the one camera picked.

    Returns:
        The protocol: the prompts' classes and ``other``, the prompts' classes reported.

    Raises:
        UsageError: When a ground-truth topic belongs to no camera or a camera has two, or a
            prompt class is not in the metadata (raised by the functions it calls).
        InputLogError: When the log has no ``semantic_classes`` metadata, or no message on a
            ground-truth topic (raised by the functions it calls).
    """

    if prompts is None:
        prompts = log_classes(path, config)
    topics = [gt_topics] if isinstance(gt_topics, str) else list(gt_topics)
    reader = FrameReader(path, ReaderOptions(camera=camera, depth_topic="", with_pose=False))
    paired, notes = pair_ground_truth(path, [c.camera for c in reader.cameras], topics)
    lookup = log_class_lookup(path, prompts)
    frame_ids: dict[str, set[str]] = {name: set() for name in paired}
    truth = {
        name: ground_truth_by_stamp(path, topic, lookup, frame_ids[name]) for name, topic in paired.items()
    }
    several = len(reader.cameras) > 1
    checked: set[str] = set()

    def samples() -> Iterator[EvalSample]:
        for frame in reader:
            own = truth.get(frame.camera, {})
            if frame.camera not in checked and frame.camera in paired:
                checked.add(frame.camera)
                notes.extend(_frame_mismatch(frame.camera, frame.frame_id, paired, frame_ids))
            if frame.stamp_ns in own:
                yield EvalSample(
                    f"{path}@{frame.camera + '@' if several else ''}{frame.stamp_ns}",
                    frame.rgb,
                    _checked(path, frame.rgb, own[frame.stamp_ns]),
                    frame.camera if several else "",
                )

    names = (*prompts.class_names, "other")
    return EvalProtocol("log", names, prompts.class_names, prompts, samples(), notes, len(reader.cameras))


def _frame_mismatch(
    camera: str, frame_id: str, paired: dict[str, str], frame_ids: dict[str, set[str]]
) -> list[str]:
    """A ground truth in another frame than its camera's images may be another camera's labels
    (stamps and sizes would not tell): said, not refused (a labeller may name another frame)."""
    theirs = frame_ids[camera] - {""}
    if not theirs or not frame_id or frame_id in theirs:
        return []
    return [
        f"ground truth {paired[camera]} is in frame {', '.join(sorted(theirs))}, camera {camera}'s images "
        f"in {frame_id}: are they its labels? (`gt_topics` CAMERA=TOPIC pairs them)"
    ]


def pair_ground_truth(
    path: Path, cameras: Sequence[str], gt_topics: Sequence[str]
) -> tuple[dict[str, str], list[str]]:
    """camera -> its ground-truth topic, and notes. ``CAMERA=TOPIC`` pairs them by name; one camera
    and one topic pair whatever their names; otherwise a topic belongs to the camera whose name
    (namespace) is its longest prefix. A topic of no camera, or two topics for one, is an error; a
    camera without one is a note."""
    if len(cameras) == 1 and len(gt_topics) == 1 and "=" not in gt_topics[0]:
        return {cameras[0]: gt_topics[0]}, []
    paired: dict[str, str] = {}
    for given in gt_topics:
        named, _, topic = given.rpartition("=")  # a ROS name never holds "="
        owners = [c for c in cameras if c == named or (not named and topic.startswith(c.rstrip("/") + "/"))]
        if not owners:
            listed = ", ".join(cameras)
            raise UsageError(
                f"{path}: `gt_topics` {given}: {named!r} is not a camera of the log (cameras: {listed})"
                if named
                else f"{path}: ground-truth topic {topic!r} is under no camera's namespace (cameras: "
                f"{listed}); pair it with its camera as `gt_topics` CAMERA={topic}"
            )
        owner = max(owners, key=len)
        if owner in paired:
            raise UsageError(f"{path}: camera {owner} has two ground-truth topics ({paired[owner]}, {topic})")
        paired[owner] = topic
    notes = [f"camera {c} has no `gt_topics`: its frames are not scored" for c in cameras if c not in paired]
    return paired, notes


def log_classes(path: Path, config: PromptConfig | None = None) -> PromptSet:
    """Every class the log's ``semantic_classes`` metadata names, prompted by its name (multi-class,
    the preset's threshold and normalisation), in id order.

    Args:
        path: The log whose metadata names the ground-truth ids (only MCAP logs carry it).
        config: The preset's prompt settings (threshold, normalisation); None: threshold 0.5 and
            the prompt set's defaults.

    Returns:
        The prompt set, one class per metadata entry, without negative prompts.

    Raises:
        InputLogError: When the log has no ``semantic_classes`` metadata, or an id in it is not an
            integer 0..254 or names two classes (raised by the functions it calls).
    """
    ids = _class_ids(path, _semantic_classes(path))
    threshold = config.mode_threshold if config is not None else 0.5
    names = sorted(ids, key=ids.__getitem__)
    classes = tuple(
        PromptClass(topic_safe(n), (n,), (), threshold, PALETTE[i % len(PALETTE)])
        for i, n in enumerate(names)
    )
    return PromptSet(classes, multi_class=True, **_normalisation(config))


def _semantic_classes(path: Path) -> dict[str, str]:

    metadata = {m.name: dict(m.metadata) for m in mcap_extras(path)[0]}
    if "semantic_classes" not in metadata:
        raise InputLogError(f"{path}: no 'semantic_classes' metadata naming the ground-truth ids")
    return metadata["semantic_classes"]


def log_class_lookup(path: Path, prompts: PromptSet) -> np.ndarray:
    """(256,) ground-truth id -> class index of ``prompts`` (other ids: index C, a class no prompt
    names), from the log's ``semantic_classes`` metadata."""
    ids = {topic_safe(name): i for name, i in _class_ids(path, _semantic_classes(path)).items()}
    missing = [c.name for c in prompts.classes if c.name not in ids]
    if missing:
        raise UsageError(f"{path}: classes {missing} are not in its semantic_classes {sorted(ids)}")
    lookup = np.full(256, len(prompts.classes), dtype=np.uint8)
    for index, c in enumerate(prompts.classes):
        lookup[ids[c.name]] = index
    return lookup


def ground_truth_by_stamp(
    path: Path, gt_topic: str, lookup: np.ndarray, frame_ids: set[str] | None = None
) -> dict[int, np.ndarray]:
    """Every ground-truth image of a log by header stamp, ids mapped through ``lookup``; the
    images' frame ids are added to ``frame_ids`` when given."""

    truth: dict[int, np.ndarray] = {}
    for message in open_message_stream(path, [gt_topic]):
        msg = message.decoded()
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        truth[stamp] = lookup[images.image_to_rgb(msg)[..., 0]]
        if frame_ids is not None:
            frame_ids.add(str(msg.header.frame_id))
    if not truth:
        raise InputLogError(f"{path}: no messages on the ground-truth topic {gt_topic!r}")
    return truth


def _class_ids(path: Path, table: dict[str, str]) -> dict[str, int]:
    """``semantic_classes`` metadata, either ``id -> name`` (the sample bag's) or ``name -> id``;
    ids are values of a mono8 ground-truth image other than the ignore id: 0..254."""
    by_id = all(_NUMBER.fullmatch(k.strip()) for k in table)
    pairs = table.items() if by_id else ((v, k) for k, v in table.items())
    ids: dict[str, int] = {}
    for text, name in pairs:
        if not _ID.fullmatch(text) or int(text) >= IGNORE_ID:
            raise InputLogError(
                f"{path}: semantic_classes metadata: class {name!r:.60} has id {text!r:.20}; "
                f"ids are integers 0..{IGNORE_ID - 1} ({IGNORE_ID} marks unlabelled pixels)"
            )
        if int(text) in ids.values():
            raise InputLogError(f"{path}: semantic_classes metadata: id {text} names two classes")
        ids[name] = int(text)
    return ids


_ID = re.compile(r"[0-9]{1,3}")
_NUMBER = re.compile(r"[+-]?[0-9]+")  # what tells an id -> name table from a name -> id one


def _checked(source: Path | str, rgb: np.ndarray, truth: np.ndarray) -> np.ndarray:
    if truth.shape != rgb.shape[:2]:
        raise InputLogError(
            f"{source}: ground truth is {truth.shape[1]}x{truth.shape[0]}, "
            f"the image {rgb.shape[1]}x{rgb.shape[0]}"
        )
    return truth


def _read_image(path: Path) -> np.ndarray:
    import cv2  # noqa: PLC0415

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputLogError(f"{path}: not an image OpenCV can read")
    return image


def _read_rgb(path: Path) -> np.ndarray:
    import cv2  # noqa: PLC0415

    image = _read_image(path)
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    return cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2RGB)
