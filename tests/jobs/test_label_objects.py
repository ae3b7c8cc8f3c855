"""`otas-logs label` with its logs and its dataset in object storage (moto's S3 server)."""

from __future__ import annotations

import json
import time

import pytest

from otas_logs.cli import main
from otas_logs.errors import UsageError
from otas_logs.jobs.label_objects import LOCK_NAME, ObjectDataset
from otas_logs.storage.urls import ObjectUrl
from tests.jobs._mcap import RANDOM, road_tree_classes

MODELS = RANDOM


@pytest.fixture(scope="module")
def classes(tmp_path_factory):
    return road_tree_classes(tmp_path_factory.mktemp("classes"))


@pytest.fixture(scope="module")
def local_logs(sample_bag, sample_ros1_bag, tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    (folder / "drive_a.mcap").write_bytes(sample_bag.read_bytes())
    (folder / "drive_b.bag").write_bytes(sample_ros1_bag.read_bytes())
    return folder


@pytest.fixture(scope="module")
def local_dataset(local_logs, classes, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "ds"
    assert (
        main(["label", str(local_logs), "-o", str(out), "--classes", str(classes), *MODELS, "--stride", "3"])
        == 0
    )
    return out


@pytest.fixture
def bucket_with_logs(s3_store, local_logs):
    bucket = s3_store.bucket()
    for path in sorted(local_logs.iterdir()):
        s3_store.put(path, f"s3://{bucket}/logs/{path.name}")
    return bucket


def _remote_label(bucket, classes, *extra, dataset="ds"):
    argv = ["label", f"s3://{bucket}/logs/", "-o", f"s3://{bucket}/{dataset}/", "--classes", str(classes)]
    return main([*argv, *MODELS, "--stride", "3", *extra])


def _rows(text: str) -> list[dict]:
    rows = [json.loads(line) for line in text.splitlines()]
    for row in rows:  # where the log was read from differs; what was labelled must not
        row.pop("log", None)
    return rows


def test_a_dataset_in_the_bucket_has_the_local_layout_and_content(
    s3_store, bucket_with_logs, classes, local_dataset
):
    bucket = bucket_with_logs
    assert _remote_label(bucket, classes) == 0
    local = {p.relative_to(local_dataset).as_posix() for p in local_dataset.rglob("*") if p.is_file()}
    local -= {".label.lock", "job.json", "manifest.jsonl"}
    keys = {k.removeprefix("ds/") for k in s3_store.keys(bucket) if k.startswith("ds/")}
    assert keys - {"job.json", "manifest.jsonl"} == local  # no lock left behind, nothing staged
    for rel in sorted(local):
        if rel.endswith(".png") and rel.startswith("masks/"):
            assert s3_store.fs.cat_file(f"{bucket}/ds/{rel}") == (local_dataset / rel).read_bytes(), rel
    manifest = s3_store.fs.cat_file(f"{bucket}/ds/manifest.jsonl").decode()
    assert _rows(manifest) == _rows((local_dataset / "manifest.jsonl").read_text())
    state = json.loads(s3_store.fs.cat_file(f"{bucket}/ds/job.json"))
    assert {s: e["status"] for s, e in state["logs"].items()} == {"drive_a": "done", "drive_b": "done"}
    assert state["logs"]["drive_a"]["path"] == f"s3://{bucket}/logs/drive_a.mcap"
    assert not s3_store.pending_uploads(bucket)


def test_a_rerun_skips_what_is_done_and_relabels_the_rest(s3_store, bucket_with_logs, classes, capsys):
    bucket = bucket_with_logs
    assert _remote_label(bucket, classes) == 0
    dataset = ObjectDataset(ObjectUrl(f"s3://{bucket}/ds/"))
    state = json.loads(dataset.read_text("job.json"))
    state["logs"]["drive_b"]["status"] = "pending"  # as a run stopped before drive_b's commit point
    dataset.write_text("job.json", json.dumps(state))
    stale = "images/drive_b/left-by-a-killed-attempt.png"
    dataset.write_text(stale, "x")
    dataset.write_text("notes/users-own.txt", "mine")  # not the job's: never deleted
    capsys.readouterr()
    assert _remote_label(bucket, classes) == 0
    out = capsys.readouterr().out
    assert "drive_a" in out and "already labelled, skipped" in out
    keys = s3_store.keys(bucket)
    assert f"ds/{stale}" not in keys and "ds/notes/users-own.txt" in keys
    manifest = _rows(dataset.read_text("manifest.jsonl"))
    images = [r["image"] for r in manifest]
    assert len(images) == len(set(images)) and any("drive_b" in i for i in images)


def test_a_second_run_is_refused_while_the_lease_is_held_and_a_stale_lease_is_taken_over(
    s3_store, bucket_with_logs, classes
):
    bucket = bucket_with_logs
    dataset = ObjectDataset(ObjectUrl(f"s3://{bucket}/ds/"))
    with dataset.lock():
        with pytest.raises(UsageError, match="another label run is writing this dataset"):
            with ObjectDataset(ObjectUrl(f"s3://{bucket}/ds/")).lock():
                pass
    assert LOCK_NAME not in {k.removeprefix("ds/") for k in s3_store.keys(bucket)}
    lease = {"run": "gone", "host": "elsewhere", "pid": 1, "expires_unix_s": time.time() - 1}
    dataset.write_text(LOCK_NAME, json.dumps(lease))  # a run killed without releasing it
    assert _remote_label(bucket, classes) == 0
    assert f"ds/{LOCK_NAME}" not in s3_store.keys(bucket)


def test_a_prefix_with_the_layout_but_no_job_file_is_refused(s3_store, bucket_with_logs, classes, capsys):
    bucket = bucket_with_logs
    s3_store.fs.pipe_file(f"{bucket}/ds/images/someone-elses.png", b"x")
    assert _remote_label(bucket, classes) != 0
    assert "has no job.json (not a label dataset)" in capsys.readouterr().err
    assert s3_store.keys(bucket) == sorted(
        ["ds/images/someone-elses.png", "logs/drive_a.mcap", "logs/drive_b.bag"]
    )


def test_the_dataset_prefix_inside_the_input_prefix_is_not_searched_for_logs(
    s3_store, bucket_with_logs, classes
):
    bucket = bucket_with_logs
    for _ in range(2):  # the second run sees the annotated MCAPs the first wrote under logs/ds/
        assert _remote_label(bucket, classes, "--format", "png,mcap", dataset="logs/ds") == 0
    state = json.loads(s3_store.fs.cat_file(f"{bucket}/logs/ds/job.json"))
    assert sorted(state["logs"]) == ["drive_a", "drive_b"]
    assert "logs/ds/annotated/drive_a.mcap" in s3_store.keys(bucket)


def test_uploads_a_killed_run_left_unfinished_are_aborted_under_the_layout_only(
    s3_store, bucket_with_logs, classes
):
    import boto3

    bucket = bucket_with_logs
    client = boto3.client("s3", endpoint_url=s3_store.endpoint)
    for key in ("ds/images/drive_a/half.png", "ds/notes/users-own-upload.bin"):  # as SIGKILL leaves them
        client.create_multipart_upload(Bucket=bucket, Key=key)
    assert _remote_label(bucket, classes) == 0
    assert [u["Key"] for u in s3_store.pending_uploads(bucket)] == ["ds/notes/users-own-upload.bin"]


def test_a_logs_upload_replaces_its_own_keys_and_no_other_logs(s3_store, tmp_path):
    from otas_logs.jobs.label_dataset import log_paths
    from otas_logs.jobs.label_objects import upload_staged_log

    bucket = s3_store.bucket()
    dataset = ObjectDataset(ObjectUrl(f"s3://{bucket}/ds/"))
    for rel in ("images/run/old.png", "images/run2/theirs.png", "coco/run2.json"):
        dataset.write_text(rel, "x")
    staging = tmp_path / "run"
    (staging / "images" / "run").mkdir(parents=True)
    (staging / "images" / "run" / "new.png").write_bytes(b"png")
    (staging / "manifest.jsonl").write_text('{"image": "images/run/new.png"}\n')
    written = upload_staged_log(dataset.url.url, "run", staging, log_paths("run"))
    assert written == ("images/run", ".job/manifest/run.jsonl")
    assert dataset.keys() == [
        ".job/manifest/run.jsonl", "coco/run2.json", "images/run/new.png", "images/run2/theirs.png"
    ]  # fmt: skip
