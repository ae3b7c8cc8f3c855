"""Who the ``tune`` page answers, and what a request body may hold (docs/tune.md "Who can use it").

The page writes files, so listening on 127.0.0.1 is not enough: a web page open in the same
browser can reach 127.0.0.1 too. A request is answered only when

- its ``Host`` is 127.0.0.1 or localhost with the served port: a site whose name was rebound to
  127.0.0.1 (DNS rebinding) sends its own name;
- a POST carries no foreign ``Origin`` and no ``Sec-Fetch-Site: cross-site`` (cross-site forms);
- anything but ``/static/`` carries the session's token, which only the URL ``otas-logs tune``
  prints holds: in the ``X-Otas-Token`` header or the ``token`` query parameter (``<img>`` URLs).

Bodies are refused over :data:`MAX_BODY` bytes before they are read, and parsed here rather than by
Flask, so that every malformed one is a 400 naming what is wrong, never a 500.

No Flask at import time: ``otas-logs tune --help`` imports none.
"""

from __future__ import annotations

import hmac
import json
import math
import secrets
from typing import TYPE_CHECKING

from otas_logs.config.label_ids import MAX_CLASSES
from otas_logs.config.preset import MAX_PROMPTS
from otas_logs.errors import UsageError

if TYPE_CHECKING:
    from flask import Request

__all__ = [
    "MAX_BODY",
    "MAX_DEPTH",
    "MAX_TEXT",
    "TOKEN_HEADER",
    "TOKEN_PARAM",
    "RequestRefused",
    "check_request",
    "new_token",
    "parse_body",
    "read_json",
]

TOKEN_HEADER = "X-Otas-Token"
TOKEN_PARAM = "token"
MAX_BODY = 1 << 20  # bytes: 254 classes of a few prompts each are tens of KB
MAX_TEXT = 1000  # characters in one prompt or name: CLIP reads 77 tokens of it
MAX_DEPTH = 8  # the page's JSON nests 5 levels (body, classes, class, prompts, prompt)
_MAX_DIGITS = 15  # integers the page sends are indices and colour bytes
_LOOPBACK = ("127.0.0.1", "localhost")
_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class RequestRefused(UsageError):
    """A request the page's server does not answer; :attr:`status` is the HTTP status."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def new_token() -> str:
    return secrets.token_urlsafe(32)


def check_request(request: Request, token: str) -> None:
    """Raise :class:`RequestRefused` (403) unless ``request`` comes from the page this server made."""
    port = str(request.environ.get("SERVER_PORT", ""))
    host = request.headers.get("Host", "")
    if not _is_loopback(host, port):
        raise RequestRefused(403, f"Host {host!r} is not this server (127.0.0.1:{port} or localhost:{port})")
    if request.method not in _SAFE_METHODS:
        origin = request.headers.get("Origin")
        if origin is not None and origin.lower() not in {f"http://{name}:{port}" for name in _LOOPBACK}:
            raise RequestRefused(403, f"Origin {origin!r} is not this page's: a cross-site request")
        if request.headers.get("Sec-Fetch-Site", "").lower() == "cross-site":
            raise RequestRefused(403, "Sec-Fetch-Site: cross-site: a cross-site request")
    if request.path.startswith("/static/"):  # the page's code, shipped in the package: no secret
        return
    given = request.headers.get(TOKEN_HEADER) or request.args.get(TOKEN_PARAM) or ""
    if not hmac.compare_digest(given.encode("utf-8", "replace"), token.encode()):
        raise RequestRefused(
            403, "no or wrong session token: open the URL that otas-logs tune printed (it ends in ?token=...)"
        )


def _is_loopback(host: str, port: str) -> bool:
    name, sep, given = host.rpartition(":")
    if not sep:  # no port: http's default
        name, given = host, "80"
    return name.lower() in _LOOPBACK and given == port


def read_json(request: Request) -> dict[str, object]:
    """The request's body as a JSON object, refused (413) unread when over :data:`MAX_BODY` bytes."""
    length = request.content_length
    if length is not None and length > MAX_BODY:
        raise RequestRefused(413, f"the body has {length} bytes; at most {MAX_BODY}")
    raw = request.get_data(cache=False)  # without a length: cut at MAX_CONTENT_LENGTH (MAX_BODY + 1)
    if len(raw) > MAX_BODY:
        raise RequestRefused(413, f"the body is over {MAX_BODY} bytes")
    return parse_body(raw)


def parse_body(raw: bytes) -> dict[str, object]:
    """``raw`` as a JSON object of bounded depth, list lengths and strings, or a 400 saying why."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise RequestRefused(400, f"the body is not UTF-8 (byte {err.start})") from None
    try:
        data = json.loads(text, parse_int=_int, parse_float=_float, parse_constant=_constant)
    except RecursionError:  # the decoder recurses once per level
        raise RequestRefused(400, f"the JSON nests too deeply (at most {MAX_DEPTH} levels)") from None
    except ValueError as err:
        raise RequestRefused(400, f"not valid JSON: {err}") from None
    if not isinstance(data, dict):
        raise RequestRefused(400, f"expected a JSON object, got a {type(data).__name__}")
    _check_values(data)
    classes = data.get("classes")
    if isinstance(classes, list) and len(classes) > MAX_CLASSES:
        raise RequestRefused(400, f"{len(classes)} classes; at most {MAX_CLASSES}")
    return data


def _int(text: str) -> int:
    if len(text.lstrip("-")) > _MAX_DIGITS:
        raise ValueError(f"integer {text[:20]}... is too large")
    return int(text)


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"number {text[:20]} is out of range")
    return value


def _constant(text: str) -> float:
    raise ValueError(f"{text} is not a number JSON allows")


def _check_values(data: object) -> None:
    stack: list[tuple[object, str, int]] = [(data, "body", 1)]
    while stack:  # not recursive: the depth is what is being checked
        value, where, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise RequestRefused(400, f"{where}: the JSON nests deeper than {MAX_DEPTH} levels")
        if isinstance(value, str):
            _check_text(value, where)
        elif isinstance(value, list):
            if len(value) > MAX_PROMPTS:
                raise RequestRefused(400, f"{where}: {len(value)} items; at most {MAX_PROMPTS}")
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value))
        elif isinstance(value, dict):
            for key, v in value.items():
                _check_text(key, f"{where}: a key")
                stack.append((v, f"{where}.{key}", depth + 1))


def _check_text(text: str, where: str) -> None:
    if len(text) > MAX_TEXT:
        raise RequestRefused(400, f"{where}: {len(text)} characters; at most {MAX_TEXT}")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as err:  # JSON's \ud800 escapes decode to strings no file can hold
        raise RequestRefused(400, f"{where}: a lone surrogate at character {err.start}") from None
