"""`otas-logs label --backend ray` on a real two-node Ray cluster whose nodes share nothing but
the (moto) S3 store: the logs and the dataset are in the bucket. A worker killed mid-log and a
node removed mid-job still end with every log labelled exactly once."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import Counter

import pytest

from tests._ray_cluster import RayCluster, environment, start_cluster
from tests.jobs._mcap import RANDOM, road_tree_classes

pytest.importorskip("ray")

LOGS = ("drive_0", "drive_1", "drive_2")


@pytest.fixture
def cluster(s3_store):
    running = start_cluster(environment())
    yield running
    running.stop()


@pytest.fixture
def bucket(s3_store, sample_bag, tmp_path):
    name = s3_store.bucket()
    for stem in LOGS:
        s3_store.put(sample_bag, f"s3://{name}/logs/{stem}.mcap")
    return name


def _start_label(cluster: RayCluster, bucket: str, tmp_path) -> subprocess.Popen:
    classes = road_tree_classes(tmp_path)
    argv = [
        sys.executable, "-m", "otas_logs", "label", f"s3://{bucket}/logs/", "-o", f"s3://{bucket}/ds/",
        "--classes", str(classes), *RANDOM, "--stride", "4",
        "--backend", "ray", "--ray-address", cluster.address,
    ]  # fmt: skip
    log = open(tmp_path / "label.log", "w")
    return subprocess.Popen(argv, env=environment(), stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)


def _wait_for_worker(cluster: RayCluster, node: str | None = None, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not cluster.task_workers("label_log", node):
        if time.monotonic() > deadline:
            raise AssertionError(f"no label_log task started on {node or 'the cluster'}")
        time.sleep(0.2)


def _check_dataset(s3_store, bucket: str, job, tmp_path) -> None:
    assert job.wait(timeout=600) == 0, (tmp_path / "label.log").read_text()[-3000:]
    state = json.loads(s3_store.fs.cat_file(f"{bucket}/ds/job.json"))
    assert {s: e["status"] for s, e in state["logs"].items()} == dict.fromkeys(LOGS, "done")
    rows = [json.loads(r) for r in s3_store.fs.cat_file(f"{bucket}/ds/manifest.jsonl").decode().splitlines()]
    images = Counter(r["image"] for r in rows)
    assert images and max(images.values()) == 1  # nothing in the manifest twice
    per_log = Counter(r["image"].split("/")[1] for r in rows)
    assert set(per_log) == set(LOGS) and len(set(per_log.values())) == 1  # each log labelled alike
    keys = s3_store.keys(bucket)
    for image in images:
        assert f"ds/{image}" in keys
    assert not any(k.startswith("ds/.staging") or k == "ds/.label.lock" for k in keys)
    assert not s3_store.pending_uploads(bucket)


def test_a_worker_killed_mid_log_is_retried_and_every_log_is_labelled_once(
    s3_store, cluster, bucket, tmp_path
):
    job = _start_label(cluster, bucket, tmp_path)
    try:
        _wait_for_worker(cluster)
        time.sleep(2)  # into the log: models built, frames being labelled
        killed = cluster.task_workers("label_log")
        for worker in killed:
            worker.kill()
        assert killed
        _check_dataset(s3_store, bucket, job, tmp_path)
    finally:
        job.kill()


def test_a_node_removed_mid_job_moves_its_logs_and_every_log_is_labelled_once(
    s3_store, cluster, bucket, tmp_path
):
    job = _start_label(cluster, bucket, tmp_path)
    try:
        _wait_for_worker(cluster, "node")
        time.sleep(2)
        cluster.kill_node("node")  # its raylet, object store and workers: the node is gone
        _check_dataset(s3_store, bucket, job, tmp_path)
    finally:
        job.kill()
