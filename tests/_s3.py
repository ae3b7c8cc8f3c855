"""A real S3-compatible server for the tests: moto in server mode on 127.0.0.1 (as s3fs's own
tests run it), with the standard AWS variables pointing at it for the whole session."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENV = {
    "AWS_ACCESS_KEY_ID": "testing-key",
    "AWS_SECRET_ACCESS_KEY": "testing-secret-do-not-print",
    "AWS_DEFAULT_REGION": "us-east-1",
}


@dataclass
class S3Store:
    """The running server: its endpoint, an s3fs file system on it, and fresh buckets."""

    endpoint: str
    fs: Any

    def bucket(self) -> str:
        """A new empty bucket (each test its own: no test sees another's keys)."""
        name = f"t-{uuid.uuid4().hex[:12]}"
        self.fs.mkdir(name)
        return name

    def put(self, local: Path, url: str) -> str:
        """Upload ``local`` to ``s3://bucket/key``; returns the URL."""
        self.fs.put_file(str(local), url.removeprefix("s3://"))
        return url

    def keys(self, bucket: str) -> list[str]:
        """Every key in ``bucket``, sorted."""
        self.fs.invalidate_cache()
        return sorted(k.removeprefix(f"{bucket}/") for k in self.fs.find(bucket))

    def pending_uploads(self, bucket: str) -> list[dict]:
        """Multipart uploads started and neither completed nor aborted."""
        import boto3

        client = boto3.client("s3", endpoint_url=self.endpoint)
        return client.list_multipart_uploads(Bucket=bucket).get("Uploads", [])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_store(log: Path) -> Iterator[S3Store]:
    """Start moto's server, point the environment at it, stop it afterwards."""
    import s3fs

    port = _free_port()
    endpoint = f"http://127.0.0.1:{port}"
    with open(log, "wb") as out:
        server = subprocess.Popen(
            [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)], stdout=out, stderr=out
        )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(endpoint, timeout=2).close()
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"moto's server did not start: {log.read_text()[-2000:]}") from None
                time.sleep(0.2)
        saved = {k: os.environ.get(k) for k in [*ENV, "AWS_ENDPOINT_URL"]}
        os.environ.update(ENV, AWS_ENDPOINT_URL=endpoint)
        try:
            yield S3Store(endpoint, s3fs.S3FileSystem(endpoint_url=endpoint, skip_instance_cache=True))
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    finally:
        server.terminate()
        server.wait(timeout=30)
