"""Logs on a web server (http://), read by range like those in a bucket; a local server in a thread."""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from otas_logs.errors import InputNotFoundError, OtasError
from otas_logs.frames.reader import FrameReader
from otas_logs.sources.detect import LogFormat
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.log_input import as_log_input
from otas_logs.storage.objects import is_folder, open_bytes
from otas_logs.storage.urls import ObjectUrl, as_location


class _Files(BaseHTTPRequestHandler):
    """Serves ``files`` (name -> bytes); answers ``Range: bytes=a-b`` with 206 unless told not to,
    as simple servers do (they send the whole body, 200)."""

    files: ClassVar[dict[str, bytes]] = {}
    ranges = True

    def log_message(self, *args: object) -> None:  # quiet
        pass

    def _body(self) -> bytes | None:
        data = self.files.get(self.path.split("?")[0].lstrip("/"))
        if data is None:
            self.send_error(404)
        return data

    def do_HEAD(self) -> None:
        data = self._body()
        if data is not None:
            self.send_response(200)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Accept-Ranges", "bytes" if self.ranges else "none")
            self.end_headers()

    def do_GET(self) -> None:
        data = self._body()
        if data is None:
            return
        wanted = re.fullmatch(r"bytes=(\d+)-(\d*)", self.headers.get("Range", ""))
        if wanted and self.ranges:
            start = int(wanted[1])
            end = min(len(data), int(wanted[2]) + 1 if wanted[2] else len(data))
            if start >= len(data):
                self.send_error(416)
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{end - 1}/{len(data)}")
            body = data[start:end]
        else:
            self.send_response(200)
            body = data
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def _serve(files: dict[str, bytes], *, ranges: bool) -> Iterator[str]:
    handler = type("Handler", (_Files,), {"files": files, "ranges": ranges})
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


@pytest.fixture(scope="module")
def web(sample_bag: Path) -> Iterator[str]:
    yield from _serve({"logs/sample.mcap": sample_bag.read_bytes()}, ranges=True)


def test_an_mcap_on_a_web_server_reads_as_the_local_file(web, sample_bag):
    url = f"{web}/logs/sample.mcap?X-Amz-Signature=websecret"
    location = as_location(url)
    assert isinstance(location, ObjectUrl)
    assert not is_folder(location)  # a web server lists nothing: a URL names one file
    log = as_log_input(url)
    assert log.format is LogFormat.MCAP
    remote, here = inspect_log(url).topics, inspect_log(sample_bag).topics
    assert [(t.topic, t.count) for t in remote] == [(t.topic, t.count) for t in here]
    remote, local = list(FrameReader(url)), list(FrameReader(sample_bag))
    assert len(remote) == len(local) > 0
    for a, b in zip(remote, local, strict=True):
        assert a.stamp_ns == b.stamp_ns
        assert np.array_equal(a.rgb, b.rgb)
    assert "websecret" not in str(log)


def test_a_missing_file_on_a_web_server_is_input_not_found(web):
    url = f"{web}/logs/missing.mcap"
    with pytest.raises(InputNotFoundError) as caught:
        as_log_input(url)
    assert url in str(caught.value)


@pytest.fixture
def rangeless(tmp_path) -> Iterator[tuple[str, bytes]]:
    data = np.random.default_rng(9).bytes(2 << 20)
    for base in _serve({"blob.bin": data}, ranges=False):
        yield f"{base}/blob.bin", data


def test_a_server_that_ignores_ranges_gives_the_right_bytes_or_an_error(rangeless):
    url, data = rangeless
    try:
        with open_bytes(as_location(url)) as stream:
            stream.seek(-100, 2)
            tail = stream.read()
            stream.seek(1 << 20)
            middle = stream.read(100)
    except OtasError:
        return  # refused, naming the URL: fine too
    assert tail == data[-100:]
    assert middle == data[1 << 20 : (1 << 20) + 100]
