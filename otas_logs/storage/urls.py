"""Object-storage URLs (``s3://``, ``gs://``, ``http(s)://``) beside local paths.

A URL is kept whole for fetching, but what is printed, logged or stored (``str``, ``repr``,
provenance) never holds a credential: a URL with a user or password in it is refused, and the
values of its query (a presigned URL's signature) are shown as ``***``.
"""

from __future__ import annotations

import posixpath
import re
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

from otas_logs.errors import UsageError

__all__ = ["SCHEMES", "Location", "ObjectUrl", "as_location", "is_url", "local_path"]

# the scheme as typed, and the fsspec protocol (and optional extra) that reads it
SCHEMES: dict[str, tuple[str, str]] = {
    "s3": ("s3", "s3"),
    "gs": ("gcs", "gcs"),
    "gcs": ("gcs", "gcs"),
    "http": ("http", ""),
    "https": ("https", ""),
}

_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*://")


@dataclass(frozen=True)
class ObjectUrl:
    """One object, or a prefix (ending in ``/``), in object storage or on a web server.

    Attributes:
        url: The URL as given (its query included), for fetching only; print the object instead.
    """

    url: str = field(repr=False)

    @property
    def scheme(self) -> str:
        return self.url.split("://", 1)[0].lower()

    @property
    def protocol(self) -> str:
        """The fsspec protocol that reads it (``s3``, ``gcs``, ``http``, ``https``)."""
        return SCHEMES[self.scheme][0]

    @property
    def fs_path(self) -> str:
        """The path fsspec is given: ``bucket/key`` for buckets, the whole URL for the web."""
        if self.protocol in ("http", "https"):
            return self.url
        return self.url.split("://", 1)[1]

    @property
    def key(self) -> str:
        """The path part, without scheme, host, query or fragment."""
        return urllib.parse.urlsplit(self.url).path

    @property
    def name(self) -> str:
        return posixpath.basename(self.key.rstrip("/"))

    @property
    def suffix(self) -> str:
        return posixpath.splitext(self.name)[1]

    @property
    def stem(self) -> str:
        return posixpath.splitext(self.name)[0]

    @property
    def is_prefix(self) -> bool:
        """Named as a folder (ends with ``/``)."""
        return self.key.endswith("/") or not self.key.strip("/")

    def within(self, prefix: ObjectUrl) -> bool:
        """Whether this is ``prefix`` or under it, as a folder (``b/run`` holds ``b/run/x``,
        never ``b/run2``)."""
        return (self.fs_path.rstrip("/") + "/").startswith(prefix.fs_path.rstrip("/") + "/")

    def __truediv__(self, name: str) -> ObjectUrl:
        parts = urllib.parse.urlsplit(self.url)
        joined = parts.path.rstrip("/") + "/" + name.lstrip("/")
        return ObjectUrl(urllib.parse.urlunsplit(parts._replace(path=joined)))

    @property
    def parent(self) -> ObjectUrl:
        parts = urllib.parse.urlsplit(self.url)
        head = posixpath.dirname(parts.path.rstrip("/"))
        return ObjectUrl(urllib.parse.urlunsplit(parts._replace(path=head.rstrip("/") + "/", query="")))

    def with_name(self, name: str) -> ObjectUrl:
        return self.parent / name

    def with_suffix(self, suffix: str) -> ObjectUrl:
        return self.with_name(self.stem + suffix)

    def __str__(self) -> str:
        parts = urllib.parse.urlsplit(self.url)
        if not parts.query:
            return self.url
        pairs = urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
        # a bare token (no '=') is a value too
        hidden = "&".join(f"{k}=***" for k, _ in pairs) if "=" in parts.query else "***"
        return urllib.parse.urlunsplit(parts._replace(query=hidden))

    def __repr__(self) -> str:
        return f"ObjectUrl({str(self)!r})"


Location = Path | ObjectUrl  # a local file or folder, or one in object storage


def is_url(text: object) -> bool:
    """Whether ``text`` is written as a URL (``scheme://``), of a scheme we read or not.

    Args:
        text: Anything; only text and ObjectUrls can be URLs.

    Returns:
        True for an ObjectUrl or text that starts with ``scheme://``.
    """
    return isinstance(text, ObjectUrl) or (isinstance(text, str) and _SCHEME.match(text) is not None)


def as_location(text: str | Path | ObjectUrl) -> Location:
    """A local path, or an :class:`ObjectUrl` for ``s3://``, ``gs://`` and ``http(s)://`` text.

    Args:
        text: What the user gave: a path or a URL (as text, a Path or an ObjectUrl).

    Returns:
        The Path or ObjectUrl (one given as such is returned as it is).

    Raises:
        UsageError: For a URL of another scheme, without a bucket or host, or with credentials
            in it (the message does not repeat them).
    """
    if isinstance(text, (Path, ObjectUrl)):
        return text
    if not is_url(text):
        return Path(text)
    parts = urllib.parse.urlsplit(text)
    scheme = parts.scheme.lower()
    shown = urllib.parse.urlunsplit(parts._replace(netloc=parts.hostname or "", query=""))
    if scheme not in SCHEMES:
        known = ", ".join(f"{s}://" for s in SCHEMES)
        raise UsageError(f"{shown}: URLs of scheme {scheme}:// are not read (known: {known})")
    if parts.username is not None or parts.password is not None:
        raise UsageError(
            f"{shown}: a URL with credentials in it is refused; give them through the environment, "
            "a profile or the instance role"
        )
    if not parts.netloc:
        raise UsageError(f"{shown}: no bucket or host in the URL")
    return ObjectUrl(text)


def local_path(location: Location) -> Path:
    """``location`` where only a local path can be: a ROS bag, which is copied from object
    storage before it is read (``sources.log_input``).

    Raises:
        UsageError: For a URL.
    """
    if isinstance(location, ObjectUrl):
        raise UsageError(f"{location}: read from a local copy only (this reader opens files by path)")
    return location
