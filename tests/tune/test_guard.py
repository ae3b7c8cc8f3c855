"""The tune server answers only its own page: other Hosts (DNS rebinding), cross-site POSTs and
requests without the session's token are refused (403), and malformed or oversized bodies are a
400 or 413 naming what is wrong, never a 500."""

from __future__ import annotations

import http.client
import io
import json
import socket
import urllib.error
import urllib.request

import pytest

from otas_logs.config.label_ids import MAX_CLASSES
from otas_logs.config.preset import MAX_PROMPTS
from otas_logs.tune.guard import MAX_BODY, MAX_DEPTH, MAX_TEXT, TOKEN_HEADER
from otas_logs.tune.server import TOKEN_KEY, TuneServer, create_app

PORT = 41623  # the test client serves no socket: this is the port its requests say they reach
BASE = f"http://127.0.0.1:{PORT}"
TOKEN = "the-session-token"
STATE = {"negatives": [], "classes": [{"name": "sky", "prompts": ["sky"]}]}
ROUTES = [
    ("GET", "/"),
    ("GET", "/api/info"),
    ("GET", "/api/frame/0.jpg"),
    ("GET", "/static/tune.js"),
    ("GET", "/static/index.html"),
    ("GET", "/no/such/page"),
    ("POST", "/api/masks"),
    ("POST", "/api/save"),
]


@pytest.fixture
def out(tmp_path):
    return tmp_path / "chosen.classes.toml"


@pytest.fixture
def client(session, out):
    return create_app(session, out=out, token=TOKEN).test_client()


def _call(client, method, path, *, host=f"127.0.0.1:{PORT}", token=TOKEN, headers=(), **kwargs):
    sent = {"Host": host, **({TOKEN_HEADER: token} if token is not None else {}), **dict(headers)}
    if method == "POST" and not {"data", "json", "environ_overrides"} & kwargs.keys():
        kwargs["json"] = STATE
    return client.open(path, method=method, base_url=BASE, headers=sent, **kwargs)


@pytest.mark.parametrize(
    "host",
    [
        f"evil.example:{PORT}",
        "evil.example",
        f"127.0.0.1.evil.example:{PORT}",
        f"localhost.evil.example:{PORT}",
        f"127.0.0.1:{PORT + 1}",
        "127.0.0.1",
        "",
    ],
)
def test_other_hosts_are_refused_on_every_route(client, out, host):
    """A site whose name is rebound to 127.0.0.1 sends its own name in Host: nothing is answered."""
    for method, path in ROUTES:
        answer = _call(client, method, path + f"?token={TOKEN}", host=host)
        assert answer.status_code == 403, (method, path, answer.status_code)
        assert "is not this server" in answer.get_data(as_text=True), (method, path)
    assert not out.exists()


def test_both_loopback_names_are_answered(client, out):
    for host in (f"127.0.0.1:{PORT}", f"localhost:{PORT}", f"LocalHost:{PORT}"):
        assert _call(client, "GET", "/api/info", host=host).status_code == 200, host
    assert _call(client, "POST", "/api/save", host=f"localhost:{PORT}").status_code == 200
    assert out.exists()


@pytest.mark.parametrize(
    "headers",
    [
        {"Origin": "http://evil.example", "Sec-Fetch-Site": "cross-site"},
        {"Origin": "http://evil.example"},
        {"Origin": "null"},
        {"Origin": f"http://127.0.0.1:{PORT + 1}"},
        {"Origin": f"https://127.0.0.1:{PORT}"},
        {"Sec-Fetch-Site": "cross-site"},
    ],
)
def test_cross_site_posts_are_refused(client, out, headers):
    for path in ("/api/save", "/api/masks"):
        answer = _call(client, "POST", path, headers=headers)
        assert answer.status_code == 403, (path, answer.status_code)
        assert "cross-site" in answer.get_json()["error"]
    assert not out.exists()


def test_posts_from_the_page_itself_are_answered(client, out):
    for origin in (BASE, f"http://localhost:{PORT}"):
        headers = {"Origin": origin, "Sec-Fetch-Site": "same-origin"}
        assert _call(client, "POST", "/api/masks", headers=headers).status_code == 200, origin
    assert _call(client, "POST", "/api/save", headers={"Origin": BASE}).get_json()["classes"] == 1
    assert out.exists()


def test_everything_but_the_static_files_needs_the_session_token(client, out):
    for token in (None, "", "wrong", TOKEN + "x", "é"):
        for method, path in ROUTES:
            answer = _call(client, method, path, token=token)
            if path.startswith("/static/"):  # the page's own code, no secret: served to anyone
                assert answer.status_code == 200, path
            else:
                assert answer.status_code == 403, (token, method, path, answer.status_code)
    assert not out.exists()
    index = _call(client, "GET", "/", token=None)
    assert index.mimetype == "text/plain" and "open the URL that otas-logs tune printed" in index.text
    assert _call(client, "GET", "/api/info", token=None).get_json()["error"].startswith("no or wrong")
    # in the header (fetch) or the query (the index, <img> URLs)
    assert _call(client, "GET", "/api/info").status_code == 200
    assert _call(client, "GET", f"/api/info?token={TOKEN}", token=None).status_code == 200
    assert _call(client, "GET", f"/?token={TOKEN}", token=None).mimetype == "text/html"
    frame = _call(client, "GET", f"/api/frame/0.jpg?token={TOKEN}", token=None)
    assert frame.status_code == 200 and frame.mimetype == "image/jpeg"


def test_each_app_has_its_own_token_and_the_url_carries_it(session, out):
    tokens = {create_app(session, out=out).config[TOKEN_KEY] for _ in range(3)}
    assert len(tokens) == 3 and all(len(t) >= 32 for t in tokens)
    app = create_app(session, out=out)
    server = TuneServer(app).start()
    try:
        token = app.config[TOKEN_KEY]
        assert server.url == f"http://127.0.0.1:{server.port}/?token={token}"
        with urllib.request.urlopen(server.url, timeout=30) as page:
            assert page.status == 200 and "tune.js" in page.read().decode()
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(server.url.split("?")[0], timeout=30)
        assert refused.value.code == 403
    finally:
        server.stop()


def _raw(port, request: bytes) -> bytes:
    """One request on a socket, the answer's bytes until the server closes; fails if it is silent
    for 20 s."""
    with socket.create_connection(("127.0.0.1", port), timeout=20) as sock:
        sock.sendall(request)
        chunks = [sock.recv(65536)]
        while chunks[-1]:
            chunks.append(sock.recv(65536))
        return b"".join(chunks)


def test_a_real_server_checks_host_and_refuses_large_bodies_unread(session, out):
    """Over a socket, as a browser reaches it: Host names the served port, and a body announced
    at 100 MB is answered 413 though none of it was sent (it is never read)."""
    app = create_app(session, out=out, token=TOKEN)
    server = TuneServer(app).start()
    try:
        for host, status in ((f"evil.example:{server.port}", 403), (f"localhost:{server.port}", 200)):
            conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=20)
            conn.request("GET", "/api/info", headers={"Host": host, TOKEN_HEADER: TOKEN})
            assert conn.getresponse().status == status, host
            conn.close()
        head = (
            f"POST /api/save HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n{TOKEN_HEADER}: {TOKEN}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {100 << 20}\r\n\r\n"
        )
        answer = _raw(server.port, head.encode())
        assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
        assert f"at most {MAX_BODY}".encode() in answer
    finally:
        server.stop()
    assert not out.exists()


class _Counted(io.BytesIO):
    """A request body that counts the bytes taken from it."""

    taken = 0

    def read(self, size=-1):
        data = super().read(size)
        self.taken += len(data)
        return data

    def readinto(self, buffer):
        n = super().readinto(buffer)
        self.taken += n
        return n


def test_bodies_over_the_limit_are_413_and_not_read(client, out):
    for path in ("/api/masks", "/api/save"):
        body = _Counted(b" " * (2 * MAX_BODY))
        overrides = {"wsgi.input": body, "CONTENT_LENGTH": str(100 << 20)}
        answer = _call(client, "POST", path, environ_overrides=overrides)
        assert answer.status_code == 413 and body.taken == 0, (path, answer.status_code, body.taken)
        assert answer.get_json()["error"] == f"the body has {100 << 20} bytes; at most {MAX_BODY}"
        # sent without a length (chunked): cut at the limit
        unsized = {"wsgi.input": io.BytesIO(b" " * (2 * MAX_BODY)), "wsgi.input_terminated": True}
        chunked = {"Transfer-Encoding": "chunked"}
        answer = _call(client, "POST", path, headers=chunked, environ_overrides=unsized)
        assert answer.status_code == 413 and "error" in answer.get_json()
    assert not out.exists()


def _nested(opening: bytes, closing: bytes, depth: int, inner: bytes = b"") -> bytes:
    return opening * depth + inner + closing * depth


MALFORMED = [
    (b'"x"', "expected a JSON object, got a str"),
    (b"[]", "expected a JSON object, got a list"),
    (b"1e999999", "number 1e999999 is out of range"),
    (b'{"classes": [{"prompts": ["a"], "threshold": 1e999999}]}', "out of range"),
    (b'{"classes": [{"prompts": ["a"], "threshold": NaN}]}', "NaN is not a number JSON allows"),
    (b'{"classes": [{"prompts": ["a"], "color": [1, 2, 1' + b"0" * 5000 + b"]}]}", "too large"),
    (b'{"classes": [{"name": "a", "prompts": ["\\ud800"]}]}', "classes[0].prompts[0]: a lone surrogate"),
    (b'{"negatives": ["\\udfff sky"]}', "a lone surrogate at character 0"),
    (b'{"\\ud800": 1}', "a lone surrogate"),
    (_nested(b"[", b"]", 10**5), "nests too deeply"),
    (_nested(b'{"a": ', b"}", 10**5, b"1"), "nests too deeply"),
    (b'{"negatives": ' + _nested(b"[", b"]", MAX_DEPTH) + b"}", f"deeper than {MAX_DEPTH} levels"),
    (b"\xff\xfe{}", "not UTF-8"),
    (b"", "not valid JSON"),
    (b'{"classes": [', "not valid JSON"),
]


@pytest.mark.parametrize(("body", "reason"), MALFORMED, ids=[r for _, r in MALFORMED])
def test_malformed_bodies_are_400_with_the_reason(client, out, body, reason):
    for path in ("/api/masks", "/api/save"):
        answer = _call(client, "POST", path, data=body, content_type="application/json")
        assert answer.status_code == 400, (path, answer.status_code)
        assert reason in answer.get_json()["error"], answer.get_json()
    assert not out.exists()


def test_a_refine_index_must_be_an_integer(client):
    for refine in (True, 1.0, "1", -1, 10**6):
        answer = _call(client, "POST", "/api/masks", json={**STATE, "refine": refine})
        assert answer.status_code == 400 and "refine" in answer.get_json()["error"], refine


def test_prompts_and_lists_are_bounded_before_the_text_encoder(client, oracle_annotated, out):
    text = oracle_annotated[2]
    longest = {"classes": [{"name": "long", "prompts": ["a" * MAX_TEXT]}]}
    assert _call(client, "POST", "/api/masks", json=longest).status_code == 200
    calls = len(text.calls)
    too_long = {"classes": [{"name": "long", "prompts": ["a" * (MAX_TEXT + 1)]}]}
    many_prompts = {"classes": [{"name": "many", "prompts": ["sky"] * (MAX_PROMPTS + 1)}]}
    many_classes = {"classes": [{"name": f"c{i}", "prompts": []} for i in range(MAX_CLASSES + 1)]}
    long_name = {"classes": [{"name": "n" * (MAX_TEXT + 1), "prompts": ["sky"]}]}
    cases = [
        (too_long, f"classes[0].prompts[0]: {MAX_TEXT + 1} characters; at most {MAX_TEXT}"),
        (many_prompts, f"classes[0].prompts: {MAX_PROMPTS + 1} items; at most {MAX_PROMPTS}"),
        (many_classes, f"{MAX_CLASSES + 1} classes; at most {MAX_CLASSES}"),
        (long_name, f"classes[0].name: {MAX_TEXT + 1} characters"),
    ]
    for body, reason in cases:
        for path in ("/api/masks", "/api/save"):
            answer = _call(client, "POST", path, json=body)
            assert answer.status_code == 400 and reason in answer.get_json()["error"], answer.get_json()
    assert len(text.calls) == calls and not out.exists()


def test_every_refusal_is_json_on_the_api(client):
    """The page shows ``error`` from the answer: each refusal on /api/ has one."""
    answers = [
        _call(client, "GET", "/api/info", token=None),
        _call(client, "GET", "/api/info", host="evil.example"),
        _call(client, "POST", "/api/save", headers={"Origin": "http://evil.example"}),
        _call(client, "POST", "/api/save", data=b"[", content_type="application/json"),
    ]
    for answer in answers:
        assert answer.mimetype == "application/json" and json.loads(answer.data)["error"]
