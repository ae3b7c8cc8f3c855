"""A real two-node Ray cluster on this machine for the tests: a head and a second node started
with ``ray start``, each with its own temp folder (its own sockets, logs and object store) and
one CPU. Stopped by process id: ``ray stop`` would stop every Ray on the host (another test
run's too)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import psutil

RAY = [sys.executable, "-c", "from ray.scripts.scripts import main; main()"]


@dataclass
class RayCluster:
    address: str
    folders: dict[str, Path] = field(default_factory=dict)  # node name -> its temp folder

    def processes(self, node: str | None = None) -> list[psutil.Process]:
        """The processes of one node (or of all): those naming its folder, and their children."""
        folders = [str(f) for n, f in self.folders.items() if node is None or n == node]
        me = psutil.Process()
        ours = {me.pid, *(p.pid for p in me.parents())}  # never this process or what started it
        found: dict[int, psutil.Process] = {}
        for proc in psutil.process_iter(["cmdline"]):
            if proc.pid in ours:
                continue
            if any(f in " ".join(proc.info["cmdline"] or ()) for f in folders):
                found[proc.pid] = proc
                for child in _children(proc):
                    found[child.pid] = child
        return list(found.values())

    def task_workers(self, name: str, node: str | None = None) -> list[psutil.Process]:
        """Worker processes running the task function ``name`` now (their title is ``ray::name``)."""
        return [p for p in self.processes(node) if _title(p).startswith(f"ray::{name}")]

    def kill_node(self, node: str) -> None:
        for proc in self.processes(node):
            _kill(proc)

    def stop(self) -> None:
        for node in reversed(list(self.folders)):
            self.kill_node(node)
        for folder in self.folders.values():
            shutil.rmtree(folder, ignore_errors=True)


def _children(proc: psutil.Process) -> list[psutil.Process]:
    try:
        return proc.children(recursive=True)
    except psutil.Error:
        return []


def _title(proc: psutil.Process) -> str:
    try:
        return " ".join(proc.cmdline())
    except psutil.Error:
        return ""


def _kill(proc: psutil.Process) -> None:
    try:
        proc.send_signal(signal.SIGKILL)
    except psutil.Error:
        pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_cluster(env: dict[str, str]) -> RayCluster:
    """Head and second node, one CPU each; ``env`` is what their workers run with."""
    port = _free_port()
    # short paths: Ray's Unix sockets live in the temp folder, and socket paths are limited to 107 bytes
    head, node = (Path(tempfile.mkdtemp(prefix=p, dir="/tmp")) for p in ("otas-rh-", "otas-rn-"))
    cluster = RayCluster(f"127.0.0.1:{port}", {"head": head, "node": node})
    common = ["--num-cpus=1", "--disable-usage-stats"]
    env = {**env, "RAY_USAGE_STATS_ENABLED": "0"}
    try:
        _run(
            [
                *RAY,
                "start",
                "--head",
                f"--port={port}",
                f"--temp-dir={head}",
                "--include-dashboard=false",
                *common,
            ],
            env,
        )
        _run([*RAY, "start", f"--address=127.0.0.1:{port}", f"--temp-dir={node}", *common], env)
        _wait_for_nodes(cluster, 2, env)
    except BaseException:
        cluster.stop()
        raise
    return cluster


def _run(argv: list[str], env: dict[str, str]) -> None:
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv[3:5])} failed: {done.stdout[-2000:]}{done.stderr[-2000:]}")


def _wait_for_nodes(cluster: RayCluster, count: int, env: dict[str, str]) -> None:
    probe = (
        "import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False); "
        "print(sum(1 for n in ray.nodes() if n['Alive']))"
    )
    deadline = time.monotonic() + 60
    while True:
        done = subprocess.run(
            [sys.executable, "-c", probe, cluster.address],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        if done.returncode == 0 and done.stdout.strip().splitlines()[-1:] == [str(count)]:
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"the Ray cluster did not come up with {count} nodes: {done.stderr[-2000:]}")
        time.sleep(1)


def environment() -> dict[str, str]:
    """This process's environment (the S3 server's variables included), without a Ray address."""
    return {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
