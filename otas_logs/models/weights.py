"""Where model weights come from: the libraries' hub caches, a local folder, or seeded random init.

A stored output's provenance says which weights made it, never where to load them from: its random
seed and the hub are followed, a folder of checkpoints only when the user names it (``--weights
DIR``), and then its files are checked against the SHA-256 digests the provenance records.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeGuard, TypeVar

import torch

from otas_logs.errors import InputLogError, InputNotFoundError, ModelLoadError, one_line, shown
from otas_logs.models.catalog import ModelSpec

WeightsKind = Literal["hub", "dir", "random", "auto"]  # auto: resolved to hub or random before use

_log = logging.getLogger("otas_logs")  # the CLI shows these on stderr; a library user decides

__all__ = [
    "RANDOM_WEIGHTS_WARNING",
    "WeightsKind",
    "WeightsSource",
    "announce_hub_download",
    "check_stored_files",
    "file_sha256",
    "from_hub",
    "hub_cached",
    "local_checkpoint",
    "missing_weights_error",
    "parse_weights",
    "read_checkpoint",
    "recorded_digests",
    "resolve_auto",
    "seeded",
    "stored_weights",
    "warn_random_weights",
]

T = TypeVar("T")

HUB_PROBE_S = 3.0  # how long to wait for the hub before saying it is unreachable

SEED_MAX = 2**63 - 1  # torch.manual_seed packs a seed into a signed 64-bit integer
SEEDS = "[0, 2**63-1]"

RANDOM_WEIGHTS_WARNING = (
    "warning: `weights='random'`: the models have seeded random weights; outputs check the pipeline "
    "and its speed, they are not segmentation results"
)


@dataclass(frozen=True)
class WeightsSource:
    """Where model weights come from (see :func:`parse_weights`).

    Attributes:
        kind: "hub" (the libraries' hub caches), "dir" (a folder of original checkpoint files),
            "random" (seeded random init) or "auto" (resolved to hub or random before use, see
            :func:`resolve_auto`).
        directory: The checkpoint folder for kind "dir"; else None.
        seed: The torch seed of the random init (kind "random"), in [0, 2**63-1].
    """

    kind: WeightsKind
    directory: Path | None = None
    seed: int = 0

    @property
    def is_random(self) -> bool:
        return self.kind == "random"

    def describe(self) -> str:
        return f"dir:{self.directory}" if self.kind == "dir" else self.kind


def parse_weights(text: str, *, seed: int = 0) -> WeightsSource:
    """``hub``, ``random``, ``auto`` (see :func:`resolve_auto`) or a folder of checkpoint files."""
    named: dict[str, WeightsKind] = {"hub": "hub", "random": "random", "auto": "auto"}
    if text in named:
        return WeightsSource(kind=named[text], seed=seed)
    directory = Path(text)
    if not directory.is_dir():
        raise InputNotFoundError(f"`weights` {text}: not 'hub', 'random', 'auto' or an existing folder")
    return WeightsSource(kind="dir", directory=directory, seed=seed)


def resolve_auto(
    source: WeightsSource, specs: list[ModelSpec], *, probe_s: float = HUB_PROBE_S
) -> WeightsSource:
    """``auto``: the hub when its caches hold every model or the hub answers; else random, loudly."""
    if source.kind != "auto":
        return source
    if all(hub_cached(spec) is not None for spec in specs) or _hub_reachable(probe_s):
        return WeightsSource(kind="hub", seed=source.seed)
    _log.warning("`weights='auto'`: no cached weights and the hub is unreachable: using RANDOM weights")
    return WeightsSource(kind="random", seed=source.seed)


def _hub_reachable(timeout_s: float = HUB_PROBE_S) -> bool:
    """Whether the hub endpoint (``HF_ENDPOINT``, default huggingface.co) accepts a connection.
    ``HF_HUB_OFFLINE`` says no without asking."""
    from urllib.parse import urlsplit  # noqa: PLC0415

    from huggingface_hub import constants  # noqa: PLC0415

    if constants.HF_HUB_OFFLINE or os.environ.get("HF_HUB_OFFLINE"):
        return False
    url = urlsplit(constants.ENDPOINT)
    port = url.port or (443 if url.scheme == "https" else 80)
    return _answers(url.hostname or "huggingface.co", port, timeout_s)


@functools.lru_cache(maxsize=8)
def _answers(host: str, port: int, timeout_s: float) -> bool:
    """A TCP connection to host:port within the timeout (asked once per process and address)."""
    import socket  # noqa: PLC0415

    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


@contextlib.contextmanager
def _hub_offline() -> Iterator[None]:
    """huggingface_hub in offline mode (its ``HF_HUB_OFFLINE``, read at call time): cached files
    load without asking the hub whether they changed, so no request waits on a dead network."""
    from huggingface_hub import constants  # noqa: PLC0415

    previous = constants.HF_HUB_OFFLINE
    constants.HF_HUB_OFFLINE = True
    try:
        yield
    finally:
        constants.HF_HUB_OFFLINE = previous


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def stored_weights(provenance: Mapping[str, Any], source: Path, specs: Sequence[ModelSpec]) -> WeightsSource:
    """The weights an output was made with (from its provenance or, without a record, that of the
    output it was made from), where following them loads nothing from a path the file names: seeded
    random weights or the hub. A folder of checkpoints is never followed: a file can name any folder,
    and a checkpoint can be made to run code. The error names the files of ``specs`` and the SHA-256
    digests that ``--weights DIR`` must hold."""
    record = _weights_record(provenance)
    text = record.get("weights", "hub")  # files older than the record were made with the hub
    if text == "random":
        return WeightsSource(kind="random", seed=_stored_seed(record.get("weights_seed"), source))
    if text == "hub":
        return WeightsSource(kind="hub")
    if isinstance(text, str) and text.startswith("dir:"):
        digests = recorded_digests(provenance, source)
        needs = ", ".join(_described(spec.local_file, digests.get(spec.local_file)) for spec in specs)
        raise ModelLoadError(
            f"{source}: was made with a folder of checkpoints ({shown(text)}), which is never loaded "
            f"from where a file says: pass `weights` DIR with {needs} (or `weights='hub'`)"
        )
    # an unknown kind is refused rather than read as the hub: other weights would answer otherwise
    raise InputLogError(
        f"{source}: provenance 'weights' is {shown(text)}, not 'hub', 'random' or 'dir:...'; "
        "pass `weights='hub'`, random or DIR"
    )


def check_stored_files(
    provenance: Mapping[str, Any], source: Path, directory: Path, specs: Sequence[ModelSpec]
) -> None:
    """Before ``--weights DIR`` loads anything for an output made with recorded checkpoint files:
    each file of ``specs`` in ``directory`` must have the SHA-256 the provenance records. A file
    without a recorded digest is the user's choice and loads (with a warning when the output was
    made with a folder); a missing file is left to the loader, which names it and the remedies."""
    digests = recorded_digests(provenance, source)
    made_with_folder = str(_weights_record(provenance).get("weights", "")).startswith("dir:")
    unchecked = []
    for spec in specs:
        path = directory / spec.local_file
        expected = digests.get(spec.local_file)
        if not path.is_file():
            continue
        if expected is None:
            unchecked.append(spec.local_file)
            continue
        try:
            actual = file_sha256(path)
        except OSError as err:
            raise ModelLoadError(f"{path}: cannot be read to check its SHA-256: {err.strerror}") from err
        if actual != expected:
            raise ModelLoadError(
                f"{source}: was made with {spec.local_file} of SHA-256 {expected[:12]}..., but {path} "
                f"has {actual[:12]}...; pass `weights` with the checkpoints that made it"
            )
    if unchecked and made_with_folder:
        _log.warning(
            "%s: its provenance records no SHA-256 of %s: loading them from %s unchecked",
            source,
            ", ".join(unchecked),
            directory,
        )


def recorded_digests(provenance: Mapping[str, Any], source: Path) -> dict[str, str]:
    """File name -> SHA-256 of the checkpoint files that made an output (``weights_files``, from the
    first record that has them: a ``prompt`` output's are those of the log it re-prompted)."""
    record: Mapping[str, Any] | None = provenance
    for _ in range(_MAX_CHAIN):
        if record is None:
            break
        files = record.get("weights_files")
        if isinstance(files, dict):
            if not all(isinstance(k, str) and _is_sha256(v) for k, v in files.items()):
                raise InputLogError(
                    f"{source}: provenance 'weights_files' must map file names to SHA-256 digests, "
                    f"got {shown(files)}"
                )
            return dict(files)
        nested = record.get("source_provenance")
        record = nested if isinstance(nested, dict) else None
    return {}


_MAX_CHAIN = 16  # outputs made from outputs; read_provenance bounds the depth anyway


def _weights_record(provenance: Mapping[str, Any]) -> Mapping[str, Any]:
    """The record that says which weights: the output's, or that of the output it was made from."""
    record = provenance
    for _ in range(_MAX_CHAIN):
        nested = record.get("source_provenance")
        if "weights" in record or not isinstance(nested, dict):
            break
        record = nested
    return record


def _stored_seed(value: object, source: Path) -> int:
    if value is None:  # random weights recorded without a seed: the default one
        return 0
    if not _valid_seed(value):
        raise InputLogError(
            f"{source}: provenance 'weights_seed' is {shown(value)}, not an integer in {SEEDS}"
        )
    return value


def _valid_seed(value: object) -> TypeGuard[int]:
    return type(value) is int and 0 <= value <= SEED_MAX  # bool is an int subclass: not a seed


def _is_sha256(value: object) -> bool:
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef" for c in value)


def _described(name: str, digest: str | None) -> str:
    return f"{name} (SHA-256 {digest[:12]}...)" if digest else f"{name} (no SHA-256 recorded)"


def read_checkpoint(path: Path) -> object:
    """A pickled checkpoint (``.pth``, ``.pt`` state dicts) through torch's weights-only unpickler:
    tensors and plain containers; nothing the file names is imported or called."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # unpickling errors have many types
        raise ModelLoadError(f"{path}: not a plain pickled checkpoint: {_unpickling_reason(err)}") from err


def _unpickling_reason(err: Exception) -> str:
    """torch's refusal without its advice to load with ``weights_only=False`` (which runs code)."""
    paragraphs = [p for p in str(err).split("\n\n") if p.strip()]
    if len(paragraphs) > 1 and paragraphs[0].startswith("Weights only load failed"):
        return one_line(Exception(paragraphs[1]))[:200]
    return (one_line(err).split(". ", maxsplit=1)[0] or type(err).__name__)[:200]


def local_checkpoint(spec: ModelSpec, source: WeightsSource) -> Path:
    if source.directory is None:
        raise ValueError("local_checkpoint needs a WeightsSource of kind 'dir'")
    path = source.directory / spec.local_file
    if not path.is_file():
        raise missing_weights_error(spec, source, detail=f"{path} not found")
    return path


def hub_cached(spec: ModelSpec) -> str | None:
    """The cached hub file of ``spec``, or None when the hub cache does not hold it."""
    from huggingface_hub import try_to_load_from_cache  # noqa: PLC0415

    for name in spec.hub_files:
        cached = try_to_load_from_cache(spec.hub_repo, name)
        if isinstance(cached, str):
            return cached
    return None


def announce_hub_download(spec: ModelSpec) -> None:
    if not os.environ.get("HF_HUB_OFFLINE") and hub_cached(spec) is None:
        _log.info(
            "%s: not in the hub cache, downloading %s "
            "(set HF_HUB_OFFLINE=1 to fail at once on machines without internet)",
            spec.name,
            spec.hub_repo,
        )


def from_hub(spec: ModelSpec, source: WeightsSource, create: Callable[[], T]) -> T:
    """Build a model from the hub with ``create``; any hub or network failure becomes the
    missing-weights error that names the hub id and both remedies.

    Cached weights load offline first (no network round trip); weights that are not cached are
    downloaded only when the hub answers, else the error comes at once instead of after the
    library's retries."""
    detail = "not in the hub cache"
    if hub_cached(spec) is not None:
        try:
            with _hub_offline():
                return create()
        except Exception as err:  # e.g. an auxiliary file is not cached: try the hub below
            detail = f"the cached copy does not load ({type(err).__name__}: {err})"
    if not _hub_reachable():
        detail += ", and the hub is unreachable (offline, or HF_HUB_OFFLINE is set)"
        raise missing_weights_error(spec, source, detail=detail)
    announce_hub_download(spec)
    try:
        return create()
    except Exception as err:  # hub and network failures come in many types
        raise missing_weights_error(spec, source, detail=f"{type(err).__name__}: {err}") from err


def missing_weights_error(spec: ModelSpec, source: WeightsSource, detail: str) -> ModelLoadError:
    """One line naming the file or hub id and both remedies."""
    detail = detail.split(". ", maxsplit=1)[0][:200]  # hub errors are paragraphs; keep the first sentence
    what = f"{spec.local_file}" if source.kind == "dir" else f"hub id {spec.hub_id} ({spec.hub_repo})"
    return ModelLoadError(
        f"{spec.name}: weights not available: {what}: {detail}; remedies: run "
        f"`otas-logs weights fetch DIR` on a machine with internet and pass `weights` DIR, "
        f"or use `weights='random'` for pipeline checks only"
    )


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Seed torch for a deterministic random init without disturbing the caller's RNG state."""
    if not _valid_seed(seed):  # torch.manual_seed says "Overflow when unpacking long long"
        raise ModelLoadError(f"weights seed {shown(seed)}: not an integer in {SEEDS}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def warn_random_weights() -> None:
    _log.warning(RANDOM_WEIGHTS_WARNING.removeprefix("warning: "))
