"""Pipeline presets: TOML files in ``pipelines/`` loaded strictly, with ``--set KEY=VALUE`` overrides.

A preset names the encoders, the token-alignment sizes (d, k, C_r), the prompts, the refiner and
the runtime. Precedence: the preset file, then ``--set`` overrides in order, then ``--no-refine``.
"""

from __future__ import annotations

import dataclasses
import math
import string
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import tomllib

from otas_logs.config.bounded import parse_toml, read_config_text
from otas_logs.config.label_ids import MAX_CLASSES
from otas_logs.config.strict import Origin, from_table
from otas_logs.errors import InputNotFoundError, PipelineConfigError

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

__all__ = [
    "LANGUAGE_ENCODERS",
    "MAX_BATCH_SIZE",
    "MAX_CLUSTERS",
    "MAX_GRID_SIZE",
    "MAX_LANGUAGE_SHORT_SIDE_PX",
    "MAX_PROMPTS",
    "MAX_TEMPLATE_CHARS",
    "MAX_VISION_SIZE_PX",
    "REFINERS",
    "VISION_ENCODERS",
    "AlignmentConfig",
    "CellDepth",
    "ClassSpec",
    "ClipGrid",
    "ClipLookup",
    "ClipNormalization",
    "ClipWeights",
    "EncoderConfig",
    "MaskPrompt",
    "MaskUpsampling",
    "Normalization",
    "PcaSolver",
    "PosEmbedResize",
    "Precision",
    "Preset",
    "PromptConfig",
    "RefineConfig",
    "RefinePrecision",
    "ResizeKernel",
    "RuntimeConfig",
    "SpatialConfig",
    "TokenNormalization",
    "VoxelOrigin",
    "VoxelPosition",
    "apply_overrides",
    "load_preset",
    "preset_dir",
    "preset_from_table",
    "preset_names",
    "validate_classes",
]

VISION_ENCODERS = ("dinov2_vits14_reg4",)
LANGUAGE_ENCODERS = ("clip_vitb16_openai",)
REFINERS = ("none", "sam2.1_hiera_t", "sam2.1_hiera_l")

# Distinct prompt texts (positives and negatives of every class) one run may encode. CLIP's text
# encoder takes about 0.1 s a prompt on a CPU core, and a class's score is a mean over its prompts,
# so thousands of them say no more than a few; docs/annotate.md states the limit.
MAX_PROMPTS = 1024
MAX_TEMPLATE_CHARS = 1000  # the prompt template (its CLIP tokens stop at 77)
MAX_VISION_SIZE_PX = 1792  # DINOv2 input side: 128 x 128 patches
MAX_LANGUAGE_SHORT_SIDE_PX = 2048  # CLIP input short side: 128 patches across
MAX_BATCH_SIZE = 256
MAX_GRID_SIZE = 256  # d
MAX_CLUSTERS = 255  # k: cluster labels are uint8

# The fixed choices of the method; the first value of each is the default of every paper preset
# (docs/parity.md says for each whether that is the reference code's, the paper's, or equal to both).
ResizeKernel = Literal["bilinear", "bicubic"]
PosEmbedResize = Literal["offset", "exact"]
ClipGrid = Literal["floor", "round"]
ClipNormalization = Literal["imagenet", "clip"]
ClipWeights = Literal["fp32", "fp16"]
ClipLookup = Literal["floor", "nearest-exact"]
KMeansBackend = Literal["torch", "sklearn"]
PcaSolver = Literal["covariance", "svd"]
TokenNormalization = Literal["native", "resampled"]
Normalization = Literal["minmax", "absolute"]
MaskUpsampling = Literal["nearest", "bilinear"]
MaskPrompt = Literal["continuous", "binary_cells", "binary_mask"]
PositionMode = Literal["direction", "xyz"]
VoxelPosition = Literal["centroid", "centre"]
VoxelOrigin = Literal["min_bound", "world"]
CellDepth = Literal["median", "reference"]
Precision = Literal["auto", "fp32", "bf16"]
RefinePrecision = Literal["fp32", "runtime"]


@dataclass(frozen=True)
class EncoderConfig:
    """The encoders and how their inputs are made (a preset's ``[encoders]`` table).

    Attributes:
        vision: Vision encoder, one of ``VISION_ENCODERS`` (DINOv2 ViT-S/14 with four registers).
        vision_size_px: DINO input side s in pixels: a frame is resized to s x s (a multiple of 14).
        language: Dense language encoder, one of ``LANGUAGE_ENCODERS`` (CLIP ViT-B/16, MaskCLIP-style).
        language_short_side_px: CLIP input short side in pixels (a multiple of 16); aspect ratio kept.
        resize: Antialiased resize kernel of both inputs.
        dino_pos_embed: DINO positional-embedding resize: bicubic with ``(n + 0.1) / 37`` ("offset",
            the reference's) or Meta's hub rule ("exact").
        clip_grid: CLIP input long side: ``int(s L / S)``, the patch remainder dropped ("floor"), or
            rounded to whole 16 px patches ("round").
        clip_normalization: CLIP input mean/std: ImageNet's (the reference's) or CLIP's own.
        clip_weights: CLIP weights in fp32, or in fp16 as OpenAI's ``clip.load`` converts them on CUDA.
    """

    vision: str = "dinov2_vits14_reg4"
    vision_size_px: int = 224  # s: DINO input is resized to s x s
    language: str = "clip_vitb16_openai"
    language_short_side_px: int = 224  # CLIP input keeps its aspect ratio
    resize: ResizeKernel = "bilinear"  # antialiased; bilinear in 8 bits as PIL (the reference)
    dino_pos_embed: PosEmbedResize = "offset"  # bicubic (n + 0.1) / 37, or "exact" (Meta's hub rule)
    clip_grid: ClipGrid = "floor"  # long side int(s L / S), remainder dropped; "round": to 16 px
    clip_normalization: ClipNormalization = "imagenet"  # the reference's; "clip": CLIP's own
    # "fp16": CLIP's layers in fp16 as OpenAI's clip.load converts them on CUDA (the reference's GPU
    # CLIP), LayerNorm in fp32; the default keeps fp32 weights (method.md: do not copy that)
    clip_weights: ClipWeights = "fp32"


@dataclass(frozen=True)
class AlignmentConfig:
    """Token alignment: grid, PCA and k-means (a preset's ``[alignment]`` table).

    Attributes:
        grid_size: d: the label and similarity maps are d x d cells.
        clusters: k: k-means clusters per image (at most d squared; labels are uint8).
        pca_components: C_r: PCA components the DINO tokens are reduced to before clustering.
        clip_lookup: CLIP grid to d x d: cell i reads CLIP cell ``floor(i h / d)`` ("floor"), or the
            cell under its centre ("nearest-exact").
        pca_solver: PCA by eigh of the covariance, or by SVD of the rows ("svd", the reference's).
        token_normalization: DINO tokens L2-normalised at the encoder's grid, then resampled to d x d
            ("native", the reference), or resampled first ("resampled", the paper's order).
        kmeans: k-means in torch (scikit-learn's algorithm), or scikit-learn itself.
        kmeans_iterations: Most Lloyd iterations.
        kmeans_tolerance: Stop when the centre shift falls below this, relative to the data's mean variance.
        seed: numpy ``RandomState`` seed of the k-means++ draws (scikit-learn's ``random_state``).
    """

    grid_size: int  # d: the label and similarity maps are d x d
    clusters: int  # k
    pca_components: int  # C_r
    clip_lookup: ClipLookup = "floor"  # CLIP grid to d x d: cell i takes floor(i h / d)
    pca_solver: PcaSolver = "covariance"  # eigh of the covariance, or "svd" of the rows (the reference's)
    # DINO tokens L2-normalised at the encoder's grid, then bilinear to d x d (the reference), or
    # "resampled": bilinear first, then normalised (the paper's order)
    token_normalization: TokenNormalization = "native"
    kmeans: KMeansBackend = "torch"  # scikit-learn's algorithm in torch, or scikit-learn itself
    kmeans_iterations: int = 300  # at most
    kmeans_tolerance: float = 1e-4  # centre shift, relative to the mean variance of the data
    seed: int = 0  # numpy RandomState seed of the k-means++ draws (scikit-learn's random_state)


@dataclass(frozen=True)
class ClassSpec:
    """One named class; the same keys as a ``--classes`` file's ``[[class]]`` tables."""

    name: str
    prompts: tuple[str, ...]
    negatives: tuple[str, ...] = ()  # added to the shared negatives
    threshold: float | None = None  # None: the preset's threshold for its normalisation mode
    color: tuple[int, ...] | None = None  # RGB; None: the fixed palette


@dataclass(frozen=True)
class PromptConfig:
    """Prompts, normalisation and thresholds (a preset's ``[prompts]`` table).

    Attributes:
        positive: Prompts of the single class (not combined with ``classes``).
        negative: Negative prompts, shared by every class in multi-class mode.
        classes: Named classes for multi-class labels.
        template: Format string each prompt is put into; one plain ``{}``.
        normalization: Per-image min-max of the score S ("minmax", the paper's), or S itself ("absolute").
        threshold: Threshold on the min-max normalised score.
        absolute_threshold: Threshold on S in "absolute" mode: above 0 is nearer the positives.
        min_range: Floor of the min-max denominator (positive).
        mask_upsampling: Masks thresholded at d x d, then upsampled nearest, or from bilinear scores.
    """

    positive: tuple[str, ...] = ()
    negative: tuple[str, ...] = ()  # shared by every class in multi-class mode
    classes: tuple[ClassSpec, ...] = ()
    template: str = "{}"
    normalization: Normalization = "minmax"
    threshold: float = 0.5  # on the min-max normalised score
    absolute_threshold: float = 0.0  # on S itself in "absolute" mode: > 0 is nearer the positives
    min_range: float = 0.05  # min-max denominator floor
    mask_upsampling: MaskUpsampling = "nearest"  # threshold d x d, then nearest; or bilinear scores

    @property
    def mode_threshold(self) -> float:
        return self.threshold if self.normalization == "minmax" else self.absolute_threshold


@dataclass(frozen=True)
class RefineConfig:
    """The mask refiner (a preset's ``[refine]`` table).

    Attributes:
        refiner: One of ``REFINERS``: "none", or a SAM 2.1 model.
        mask_prompt: What SAM 2.1's mask prompt is made from: the continuous score (the paper's), the
            score binarised at d x d ("binary_cells"), or the image-sized mask ("binary_mask").
        mask_logit: The prompt in [0, 1] becomes logits in [-mask_logit, mask_logit] (positive).
        precision: SAM 2.1 in fp32 outside any autocast (the reference's), or ``runtime.precision``'s
            ("runtime").
    """

    refiner: str = "none"
    mask_prompt: MaskPrompt = "continuous"  # what SAM 2.1's mask prompt is made from
    mask_logit: float = 10.0  # the prompt in [0, 1] becomes logits in [-mask_logit, mask_logit]
    # SAM 2.1 in fp32 outside any autocast (the reference's SAM2ImagePredictor), or "runtime":
    # runtime.precision's, as the encoders (bf16 autocast on CUDA with "auto")
    precision: RefinePrecision = "fp32"


@dataclass(frozen=True)
class SpatialConfig:
    """OTAS Spatial: clustering across keyframes and the voxel map (a preset's ``[spatial]`` table).

    Attributes:
        voxel_size_m: Voxel edge in metres.
        max_depth_m: Depths beyond this (metres) are invalid.
        position_weight: Scale of the positional term appended to the visual tokens (0: none).
        position_mode: Positional term: the unit vector of the world point (the reference's), or "xyz".
        window: Keyframes clustered jointly; 0: all keyframes of the log (the reference's).
        voxel_position: A voxel's point: its members' centroid, or the voxel's centre.
        voxel_origin: Voxel grid corner: the first window's minimum, or the world origin.
        cell_depth: A cell's depth: the median valid depth of the cell (the paper's), or the
            reference code's one-pixel rule ("reference").
    """

    voxel_size_m: float = 0.5
    max_depth_m: float = 100.0  # the reference's spatial_max_depth
    position_weight: float = 1.0  # scale of the positional term appended to the visual tokens
    position_mode: PositionMode = "direction"  # unit(world point) (reference) or "xyz"
    window: int = 0  # keyframes clustered jointly; 0: all keyframes of the log (reference)
    voxel_position: VoxelPosition = "centroid"  # a voxel's point: its members' centroid, or "centre"
    voxel_origin: VoxelOrigin = "min_bound"  # grid corner: the first window's minimum, or "world"
    # a cell's point: its median valid depth at its centre (paper), or "reference": the reference
    # code's rule (its top-left pixel, the ray through pixel int((j + 0.5) W / d), only NaN dropped)
    cell_depth: CellDepth = "median"


@dataclass(frozen=True)
class RuntimeConfig:
    """How models run (a preset's ``[runtime]`` table).

    Attributes:
        batch_size: Frames per encoder batch.
        precision: "auto": bf16 autocast on CUDA, fp32 on CPU; "fp32"; or "bf16": autocast on either.
        keyframe_memory_mb: OTAS Spatial holds keyframes in memory up to this many MB, then spills
            them (0: spill every keyframe).
        gpus_per_task: The GPUs one log's task asks for when ``label`` runs on a Ray cluster with
            GPUs (0.5: two logs share a GPU; 0: CPU only).
    """

    batch_size: int = 4
    precision: Precision = "auto"  # auto: bf16 autocast on CUDA, fp32 on CPU
    keyframe_memory_mb: int = 256  # OTAS Spatial: keyframes held in memory up to this, then spilled
    gpus_per_task: float = 1.0  # label on Ray: the GPUs of one log's task, on a cluster with GPUs


@dataclass(frozen=True)
class Preset:
    """A pipeline preset: every setting of a run, one table of the TOML file each.

    Attributes:
        name: The preset's name.
        alignment: Grid, PCA and k-means sizes (d, k, C_r); required.
        description: What the preset is, for people.
        encoders: The vision and language encoders and their inputs.
        prompts: Prompts, normalisation and thresholds.
        refine: The mask refiner.
        spatial: OTAS Spatial settings; None for per-frame (2D) presets.
        runtime: Batch size, precision and keyframe memory.
    """

    name: str
    alignment: AlignmentConfig
    description: str = ""
    encoders: EncoderConfig = field(default_factory=EncoderConfig)
    prompts: PromptConfig = field(default_factory=PromptConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    spatial: SpatialConfig | None = None
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)

    def without_refiner(self) -> Preset:
        return dataclasses.replace(self, refine=dataclasses.replace(self.refine, refiner="none"))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def preset_dir() -> Traversable:
    """The preset files: ``pipelines/`` of the checkout, shipped in the wheel as ``otas_logs.pipelines``."""
    return resources.files("otas_logs.pipelines")


def preset_names() -> list[str]:
    """The names of the shipped presets (the ``.toml`` files of :func:`preset_dir`).

    Returns:
        The names without ``.toml``, sorted.
    """
    return sorted(p.name.removesuffix(".toml") for p in preset_dir().iterdir() if p.name.endswith(".toml"))


def load_preset(name_or_path: str, overrides: Sequence[str] = (), *, refine: bool = True) -> Preset:
    """Load a preset by name (``small``) or path, apply ``--set`` overrides, validate every field.

    Args:
        name_or_path: A shipped preset's name (see :func:`preset_names`) or a ``.toml`` file.
        overrides: ``KEY=VALUE`` strings applied in order (VALUE parsed as TOML, else a bare string).
        refine: False sets ``refine.refiner`` to "none" (as ``--no-refine``).

    Returns:
        The validated preset.

    Raises:
        InputNotFoundError: When the ``.toml`` file does not exist, or the path is a folder.
        PipelineConfigError: When the name is no preset, or the file, an override or a field is invalid.
    """
    path = _preset_path(name_or_path)
    text = read_config_text(path, "preset file") if isinstance(path, Path) else path.read_text("utf-8")
    return preset_from_table(parse_toml(text, str(path)), overrides, source=str(path), refine=refine)


def preset_from_table(
    table: Mapping[str, Any], overrides: Sequence[str] = (), *, source: str, refine: bool = True
) -> Preset:
    """A preset from a parsed table (a file, or the ``preset_config`` stored in an output)."""
    table, set_keys = apply_overrides(table, overrides)

    def origin(dotted: str) -> str:
        for key, text in set_keys.items():
            if dotted == key or dotted.startswith(key + ".") or dotted.startswith(key + "["):
                return f"`overrides` {text}"
        return source

    preset = from_table(Preset, table, origin)
    _validate(preset, origin)
    return preset if refine else preset.without_refiner()


def apply_overrides(table: Mapping[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], dict]:
    """Apply ``KEY=VALUE`` strings (VALUE parsed as TOML, else taken as a bare string)."""
    out = _deep_copy(table)
    set_keys: dict[str, str] = {}
    for text in overrides:
        key, sep, raw = text.partition("=")
        key = key.strip()
        if not sep or not key:
            raise PipelineConfigError(f"`overrides` {text!r}: expected KEY=VALUE, e.g. alignment.clusters=8")
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise PipelineConfigError(f"`overrides` {text}: {part!r} is not a table")
            node = child
        node[parts[-1]] = _parse_value(raw.strip(), text)
        set_keys[key] = text
    return out, set_keys


def _parse_value(raw: str, text: str) -> Any:
    try:
        return parse_toml(f"v = {raw}", f"`overrides` {text}")["v"]
    except PipelineConfigError as err:
        if isinstance(err.__cause__, tomllib.TOMLDecodeError):
            return raw  # bare words: --set prompts.template=photo
        raise  # nested too deep, or too long


def _deep_copy(table: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in table.items()}


def _preset_path(name_or_path: str) -> Path | Traversable:
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.is_file():
        if not path.is_file():
            raise InputNotFoundError(f"{path}: preset file not found")
        return path
    candidate = preset_dir() / f"{name_or_path}.toml"
    if candidate.is_file():  # a folder of that name here (logs called "spatial") does not hide it
        return candidate
    known = ", ".join(preset_names()) or "none found"
    if path.exists():
        raise InputNotFoundError(f"{path}: a folder, not a preset file (presets: {known}; or a .toml path)")
    raise PipelineConfigError(f"unknown preset {name_or_path!r} (presets: {known}; or give a .toml path)")


_UNSET = object()


def _fills(template: str) -> bool:
    """Whether ``template`` holds exactly one plain ``{}`` and no other field. Checked on the parsed
    fields before anything is formatted: ``{:>300000000}`` pads to 300 MB, and escaped braces
    (``{{}}``) contain the text ``{}`` without being a field."""
    try:
        fields = [(f, spec, conv) for _, f, spec, conv in string.Formatter().parse(template) if f is not None]
    except ValueError:  # an unmatched brace
        return False
    if fields != [("", "", None)]:
        return False
    return len(template.format("prompt")) <= len(template) + len("prompt")  # the escapes only shrink it


def _check(ok: bool, origin: Origin, key: str, message: str, value: object = _UNSET) -> None:
    if not ok:
        got = "" if value is _UNSET else f", got {value!r}"
        raise PipelineConfigError(f"{origin(key)}: {key} {message}{got}")


def _in_range(p: Preset, origin: Origin, key: str, ok: Callable[[Any], bool], message: str) -> None:
    """Check the value at dotted ``key`` of the preset; the error names the key and the value."""
    section, name = key.split(".")
    value = getattr(getattr(p, section), name)
    _check(ok(value), origin, key, message, value)


def validate_classes(classes: Sequence[ClassSpec], origin: Origin, key: str) -> None:
    """Names unique and non-empty, at least one prompt each, colours RGB bytes."""
    names = [c.name for c in classes]
    _check(
        len(names) <= MAX_CLASSES,
        origin,
        key,
        f"has {len(names)} classes; labels are uint8, at most {MAX_CLASSES}",
    )
    texts = len({t for c in classes for t in (*c.prompts, *c.negatives)})
    _check(texts <= MAX_PROMPTS, origin, key, f"has {texts} distinct prompts; at most {MAX_PROMPTS} per run")
    _check(len(set(names)) == len(names), origin, key, f"has duplicate names {names}")
    for i, c in enumerate(classes):
        _check(bool(c.name.strip()), origin, f"{key}[{i}].name", "must not be empty")
        _check(bool(c.prompts), origin, f"{key}[{i}].prompts", "must name at least one prompt")
        finite = c.threshold is None or math.isfinite(c.threshold)
        _check(finite, origin, f"{key}[{i}].threshold", "must be a finite number")
        ok = c.color is None or (len(c.color) == 3 and all(0 <= v <= 255 for v in c.color))
        _check(ok, origin, f"{key}[{i}].color", "must be three integers 0..255 (RGB)")


def _validate(p: Preset, origin: Origin) -> None:
    e, a, pr = p.encoders, p.alignment, p.prompts
    _check(e.vision in VISION_ENCODERS, origin, "encoders.vision", f"must be one of {VISION_ENCODERS}")
    _check(
        e.language in LANGUAGE_ENCODERS, origin, "encoders.language", f"must be one of {LANGUAGE_ENCODERS}"
    )
    # bounded: these size the encoders' inputs, and a value that needs tens of GB is refused
    # here rather than killed by the kernel's out-of-memory killer mid-run
    _check(
        14 <= e.vision_size_px <= MAX_VISION_SIZE_PX and e.vision_size_px % 14 == 0,
        origin,
        "encoders.vision_size_px",
        f"must be a multiple of 14 in 14..{MAX_VISION_SIZE_PX}",
        e.vision_size_px,
    )
    _check(
        16 <= e.language_short_side_px <= MAX_LANGUAGE_SHORT_SIDE_PX and e.language_short_side_px % 16 == 0,
        origin,
        "encoders.language_short_side_px",
        f"must be a multiple of 16 in 16..{MAX_LANGUAGE_SHORT_SIDE_PX}",
        e.language_short_side_px,
    )
    # every float key is finite already (config.strict); here: the ranges that mean something
    checks: list[tuple[str, Callable[[Any], bool], str]] = [
        ("alignment.grid_size", lambda v: 1 <= v <= MAX_GRID_SIZE, f"must be in 1..{MAX_GRID_SIZE}"),
        (
            "alignment.clusters",
            lambda v: 1 <= v <= MAX_CLUSTERS,
            f"must be in 1..{MAX_CLUSTERS} (labels are uint8)",
        ),
        ("alignment.pca_components", lambda v: 1 <= v <= 384, "must be in 1..384"),
        ("alignment.clusters", lambda v: v <= a.grid_size**2, "must not exceed grid_size squared"),
        ("alignment.kmeans_iterations", lambda v: v >= 1, "must be at least 1"),
        ("alignment.kmeans_tolerance", lambda v: v >= 0, "must not be negative"),
        ("alignment.seed", lambda v: 0 <= v < 2**32, "must be in 0..2**32 - 1 (a RandomState seed)"),
        ("prompts.min_range", lambda v: v > 0, "must be positive"),
        ("refine.mask_logit", lambda v: v > 0, "must be positive"),
        ("runtime.batch_size", lambda v: 1 <= v <= MAX_BATCH_SIZE, f"must be in 1..{MAX_BATCH_SIZE}"),
        ("runtime.keyframe_memory_mb", lambda v: v >= 0, "must not be negative (0: spill every keyframe)"),
        ("runtime.gpus_per_task", lambda v: 0 <= v <= 8, "must be in 0..8"),
    ]
    if p.spatial is not None:
        checks += [
            ("spatial.voxel_size_m", lambda v: v > 0, "must be positive"),
            ("spatial.max_depth_m", lambda v: v > 0, "must be positive"),
            ("spatial.position_weight", lambda v: v >= 0, "must not be negative"),
            ("spatial.window", lambda v: v >= 0, "must be 0 (all keyframes) or more"),
        ]
    for key, ok, message in checks:
        _in_range(p, origin, key, ok, message)
    _check(
        p.spatial is None or a.pca_solver == "covariance",
        origin,
        "alignment.pca_solver",
        "must be 'covariance' with [spatial]: OTAS Spatial sums the covariance over its keyframes in passes",
        a.pca_solver,
    )
    _check(
        len(pr.template) <= MAX_TEMPLATE_CHARS,
        origin,
        "prompts.template",
        f"must be at most {MAX_TEMPLATE_CHARS} characters (CLIP reads 77 tokens)",
        f"{len(pr.template)} characters",
    )
    _check(
        _fills(pr.template),
        origin,
        "prompts.template",
        "must hold one plain {} where the prompt goes (no format spec, conversion or other field)",
        pr.template,
    )
    _check(
        not (pr.positive and pr.classes),
        origin,
        "prompts.classes",
        "cannot be combined with prompts.positive (use one class per positive set)",
    )
    validate_classes(pr.classes, origin, "prompts.classes")
    _check(p.refine.refiner in REFINERS, origin, "refine.refiner", f"must be one of {REFINERS}")
