"""Where model weights come from: the libraries' hub caches, a local folder, or seeded random init."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

import torch

from otas_logs.errors import InputNotFoundError, ModelLoadError
from otas_logs.models.catalog import ModelSpec

WeightsKind = Literal["hub", "dir", "random", "auto"]  # auto: resolved to hub or random before use

_log = logging.getLogger("otas_logs")  # the CLI shows these on stderr; a library user decides

__all__ = [
    "RANDOM_WEIGHTS_WARNING",
    "WeightsKind",
    "WeightsSource",
    "announce_hub_download",
    "file_sha256",
    "from_hub",
    "hub_cached",
    "local_checkpoint",
    "missing_weights_error",
    "parse_weights",
    "resolve_auto",
    "seeded",
    "stored_weights",
    "warn_random_weights",
]

T = TypeVar("T")

HUB_PROBE_S = 3.0  # how long to wait for the hub before saying it is unreachable

RANDOM_WEIGHTS_WARNING = (
    "warning: --weights random: the models have seeded random weights; outputs check the pipeline "
    "and its speed, they are not segmentation results"
)


@dataclass(frozen=True)
class WeightsSource:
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
        raise InputNotFoundError(f"--weights {text}: not 'hub', 'random', 'auto' or an existing folder")
    return WeightsSource(kind="dir", directory=directory, seed=seed)


def resolve_auto(
    source: WeightsSource, specs: list[ModelSpec], *, probe_s: float = HUB_PROBE_S
) -> WeightsSource:
    """``auto``: the hub when its caches hold every model or the hub answers; else random, loudly."""
    if source.kind != "auto":
        return source
    if all(hub_cached(spec) is not None for spec in specs) or _hub_reachable(probe_s):
        return WeightsSource(kind="hub", seed=source.seed)
    _log.warning("--weights auto: no cached weights and the hub is unreachable: using RANDOM weights")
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
    """The weights an output was made with, from its provenance (or, without a record, that of the
    output it was made from): seeded random weights, the hub, or the same checkpoint folder, whose
    files of ``specs`` must still have the recorded SHA-256."""
    record: Mapping[str, Any] = provenance
    if "weights" not in record and isinstance(record.get("source_provenance"), dict):
        record = record["source_provenance"]
    text = str(record.get("weights", "hub"))
    seed = record.get("weights_seed")
    if text == "random":
        return WeightsSource(kind="random", seed=int(seed) if isinstance(seed, int) else 0)
    if not text.startswith("dir:"):
        return WeightsSource(kind="hub")
    directory = Path(text.removeprefix("dir:"))
    if not directory.is_dir():
        raise ModelLoadError(
            f"{source}: was made with the checkpoints in {directory}, which is not there any more; "
            "pass --weights DIR with the same files (or --weights hub)"
        )
    hashes = record.get("weights_files")
    if not isinstance(hashes, dict):
        hashes = {}
    for spec in specs:
        expected, path = hashes.get(spec.local_file), directory / spec.local_file
        if expected is not None and path.is_file() and file_sha256(path) != expected:
            raise ModelLoadError(
                f"{source}: was made with {spec.local_file} of SHA-256 {expected[:12]}..., but "
                f"{path} is another file; pass --weights with the checkpoints that made it"
            )
    return WeightsSource(kind="dir", directory=directory)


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
        f"`otas-logs weights fetch DIR` on a machine with internet and pass --weights DIR, "
        f"or use --weights random for pipeline checks only"
    )


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Seed torch for a deterministic random init without disturbing the caller's RNG state."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def warn_random_weights() -> None:
    _log.warning(RANDOM_WEIGHTS_WARNING.removeprefix("warning: "))
