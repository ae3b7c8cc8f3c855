"""``otas-logs weights fetch`` / ``check``: original checkpoint files in a folder, or the hub caches.

A robot or cluster node without internet gets its weights as one folder, fetched on a connected
machine and copied over; ``--weights DIR`` then loads (and converts) those files.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from otas_logs.errors import ModelLoadError
from otas_logs.models.catalog import ModelSpec
from otas_logs.models.weights import hub_cached

__all__ = ["WeightStatus", "check_weights", "fetch_weights"]


@dataclass(frozen=True)
class WeightStatus:
    spec: ModelSpec
    present: bool
    location: str  # the file, or the hub repo and file names looked for

    def describe(self) -> str:
        state = "present" if self.present else "missing"
        return f"{self.spec.name:20} {state:8} {self.location}"


def check_weights(specs: Iterable[ModelSpec], directory: Path | None = None) -> list[WeightStatus]:
    """What is present: ``directory``'s original files, or (without one) the libraries' hub caches.

    A file in ``directory`` counts as present when it exists and is not empty.

    Args:
        specs: The models to look for.
        directory: The folder of original checkpoint files; None: the hub caches.

    Returns:
        One status per model, in ``specs`` order.
    """
    statuses = []
    for spec in specs:
        if directory is not None:
            path = directory / spec.local_file
            statuses.append(WeightStatus(spec, path.is_file() and path.stat().st_size > 0, str(path)))
        else:
            statuses.append(_hub_status(spec))
    return statuses


def _hub_status(spec: ModelSpec) -> WeightStatus:
    cached = hub_cached(spec)
    if cached is not None:
        return WeightStatus(spec, True, cached)
    return WeightStatus(spec, False, f"hub cache: {spec.hub_repo} ({' or '.join(spec.hub_files)})")


def fetch_weights(
    specs: Iterable[ModelSpec],
    directory: Path,
    *,
    urls: Mapping[str, str] | None = None,
    progress: bool = False,
    on_file: Callable[[str], None] = lambda _message: None,
) -> list[Path]:
    """Download each missing original file into ``directory`` (atomically; SHA-256 checked where known).

    ``urls`` replaces the download address of named models (mirrors, tests); ``progress`` lets torch
    draw its download bar on stderr (the CLI's choice; the library is quiet by default).

    Args:
        specs: The models to fetch.
        directory: The folder to write into (made when missing).
        urls: Model name to download address, replacing the catalog's.
        progress: Let torch draw its download bar on stderr.
        on_file: Called with one message per model (already present, or downloading).

    Returns:
        The paths of the files written (not those already present).

    Raises:
        ModelLoadError: When a download fails or its SHA-256 does not match.
    """
    import torch.hub  # noqa: PLC0415

    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for status in check_weights(specs, directory):
        spec, path = status.spec, directory / status.spec.local_file
        if status.present:
            on_file(f"{spec.name}: {path} already present")
            continue
        url = (urls or {}).get(spec.name, spec.url)
        on_file(f"{spec.name}: downloading {url}")
        try:
            # download_url_to_file writes a temporary file beside ``path`` and renames it when complete.
            torch.hub.download_url_to_file(
                url, str(path), hash_prefix=spec.sha256_prefix or None, progress=progress
            )
        except (OSError, RuntimeError, ValueError) as err:
            raise ModelLoadError(f"{spec.name}: download of {url} failed: {err}") from err
        written.append(path)
    return written
