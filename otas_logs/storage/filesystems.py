"""The fsspec file system behind a URL, and its errors as one line naming the URL.

Credentials come from where each library looks: for ``s3://`` the ``AWS_*`` environment,
``~/.aws`` profiles and the instance role (botocore), and ``AWS_ENDPOINT_URL`` for an
S3-compatible store; for ``gs://`` ``GOOGLE_APPLICATION_CREDENTIALS`` and the metadata server.
Transient errors are retried by the libraries themselves (configured here, not re-written).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
from collections.abc import Iterator
from typing import Any

from otas_logs.errors import InputLogError, InputNotFoundError, OtasError, OutputError, UsageError, one_line
from otas_logs.storage.urls import SCHEMES, ObjectUrl

__all__ = ["filesystem", "storage_errors"]

# botocore's own retry modes: "standard" backs off on throttling and 5xx as well as on network errors
_S3_CONFIG = {"retries": {"mode": "standard", "max_attempts": 8}, "connect_timeout": 20, "read_timeout": 120}
_MODULES = {"s3": "s3fs", "gcs": "gcsfs", "http": "aiohttp", "https": "aiohttp"}


def filesystem(url: ObjectUrl) -> Any:
    """The fsspec file system that reads and writes ``url`` (one per protocol and process).

    Raises:
        UsageError: When the package that reads the scheme is not installed (naming the extra).
    """
    try:
        importlib.import_module(_MODULES[url.protocol])
    except ImportError as err:
        extra = SCHEMES[url.scheme][1]
        how = f"pip install 'otas-logs[{extra}]'" if extra else f"pip install {_MODULES[url.protocol]}"
        raise UsageError(f"{url}: reading {url.scheme}:// needs {_MODULES[url.protocol]} ({how})") from err
    # keyed by the endpoint too: a process (a test) may point AWS_ENDPOINT_URL elsewhere later
    return _filesystem(url.protocol, os.environ.get("AWS_ENDPOINT_URL", ""))


@functools.cache
def _filesystem(protocol: str, endpoint: str) -> Any:
    import fsspec  # noqa: PLC0415

    if protocol == "s3":
        extra = {"endpoint_url": endpoint} if endpoint else {}
        # no listings cache: another process (a worker, another run) writes the same prefixes
        return fsspec.filesystem(
            "s3", config_kwargs=_S3_CONFIG, default_cache_type="none", use_listings_cache=False, **extra
        )
    return fsspec.filesystem(protocol, use_listings_cache=False)


@contextlib.contextmanager
def storage_errors(url: ObjectUrl, *, writing: bool = False) -> Iterator[None]:
    """Turn what fsspec and its back ends raise into one line naming ``url``."""
    failed = OutputError if writing else InputLogError
    try:
        yield
    except OtasError:
        raise
    except FileNotFoundError as err:
        what = "no such object" if _bucket_exists(url) else "no such bucket"
        if writing:
            raise OutputError(f"{url}: cannot be written ({what})") from err
        raise InputNotFoundError(f"{url}: {what}") from err
    except PermissionError as err:
        raise failed(f"{url}: access denied ({one_line(err)})") from err
    except (OSError, ValueError, TimeoutError) as err:
        raise failed(f"{url}: cannot be {'written' if writing else 'read'} ({one_line(err)})") from err
    except Exception as err:
        # botocore's NoCredentialsError and friends derive from neither OSError nor ValueError
        if type(err).__module__.split(".")[0] not in ("botocore", "aiobotocore", "google", "aiohttp"):
            raise
        if "credential" in type(err).__name__.lower():
            raise failed(
                f"{url}: no credentials found (environment, profile or instance role): {one_line(err)}"
            ) from err
        raise failed(f"{url}: cannot be {'written' if writing else 'read'} ({one_line(err)})") from err


def _bucket_exists(url: ObjectUrl) -> bool:
    """After a not-found: whether the bucket is there (a web server: whether its host answers)."""
    if url.protocol in ("http", "https"):
        return True
    bucket = url.fs_path.split("/", 1)[0]
    try:
        return bool(_filesystem(url.protocol, os.environ.get("AWS_ENDPOINT_URL", "")).exists(bucket))
    except Exception:  # denied listing, say: the object is what was asked for
        return True
