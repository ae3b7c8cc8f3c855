"""The CLI's commands on object storage: logs read from ``s3://`` URLs, outputs written to ``s3://``
(uploaded whole once complete, nothing left behind on failure), against a real moto S3 server."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

import otas_logs.jobs.annotate as annotate_job
from otas_logs.cli import main
from otas_logs.formats.annotated_log import AnnotatedLog
from otas_logs.storage import staging
from tests._s3 import ENV

RANDOM = ["--weights", "random", "--device", "cpu", "--no-refine", "--preset", "small"]
SECRETS = [ENV["AWS_SECRET_ACCESS_KEY"], ENV["AWS_ACCESS_KEY_ID"]]
CAMERA = "/camera/color/image_raw"


def _temp_folders(prefix: str) -> set[str]:
    """The names in the system's temporary folder that start with ``prefix``."""
    return {p.name for p in Path(tempfile.gettempdir()).glob(f"{prefix}*")}


def _made_temp_folders(monkeypatch, prefix: str) -> list[Path]:
    """Every folder ``tempfile.mkdtemp`` makes with ``prefix`` from now on (in this test)."""
    made: list[Path] = []
    real = tempfile.mkdtemp

    def spy(*args, **kwargs):
        path = real(*args, **kwargs)
        if Path(path).name.startswith(prefix):
            made.append(Path(path))
        return path

    monkeypatch.setattr(tempfile, "mkdtemp", spy)
    return made


def _download(s3_store, url: str, local: Path) -> Path:
    s3_store.fs.get_file(url.removeprefix("s3://"), str(local))
    return local


def _object_bytes(s3_store, url: str) -> bytes:
    s3_store.fs.invalidate_cache()
    return bytes(s3_store.fs.cat_file(url.removeprefix("s3://")))


@pytest.fixture(scope="module")
def remote(s3_store, sample_bag):
    """A bucket holding the sample log at ``logs/sample.mcap`` and its annotation (with a Rerun
    recording) under ``out/``, annotated once for the module."""
    bucket = s3_store.bucket()
    log = s3_store.put(sample_bag, f"s3://{bucket}/logs/sample.mcap")
    out, rrd = f"s3://{bucket}/out/s.otas.mcap", f"s3://{bucket}/out/s.rrd"
    args = ["annotate", log, "-o", out, "--rrd", rrd, *RANDOM, "--prompt", "road", "--max-frames", "3"]
    assert main(args) == 0
    return bucket, log, out, rrd


# -- reading ---------------------------------------------------------------------------------------


def test_info_reads_a_remote_log(remote, capsys):
    _, log, _, _ = remote
    capsys.readouterr()
    assert main(["info", log]) == 0
    assert CAMERA in capsys.readouterr().out


def test_info_on_a_missing_key_is_a_usage_error_naming_the_url(remote, capsys):
    bucket, _, _, _ = remote
    missing = f"s3://{bucket}/logs/missing.mcap"
    capsys.readouterr()
    assert main(["info", missing]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert missing in err


def test_frames_reads_a_remote_log(remote, capsys):
    _, log, _, _ = remote
    assert main(["frames", log, "--max-frames", "3"]) == 0


# -- writing ---------------------------------------------------------------------------------------


def test_annotate_uploads_both_outputs_with_the_input_in_the_provenance(remote, s3_store, tmp_path):
    bucket, log, out, rrd = remote
    keys = s3_store.keys(bucket)
    assert "out/s.otas.mcap" in keys and "out/s.rrd" in keys
    assert s3_store.pending_uploads(bucket) == []
    local = _download(s3_store, out, tmp_path / "s.otas.mcap")
    annotated = AnnotatedLog.open(local)
    assert any(CAMERA in t for t in annotated.topics)
    record = annotated.provenance.as_dict()
    assert record["command"] == "annotate"
    assert record["input_path"] == log
    assert record["input_file"] == "sample.mcap"
    mcap_bytes, rrd_bytes = local.read_bytes(), _object_bytes(s3_store, rrd)
    assert rrd_bytes
    for secret in SECRETS:
        assert secret.encode() not in mcap_bytes
        assert secret.encode() not in rrd_bytes
        assert secret not in str(record)


def test_annotate_refuses_an_existing_key_unless_overwriting(remote, s3_store, tmp_path, capsys):
    bucket, log, _, _ = remote
    target = f"s3://{bucket}/existing/s.otas.mcap"
    sentinel = tmp_path / "sentinel"
    sentinel.write_bytes(b"not an annotation")
    s3_store.put(sentinel, target)
    args = ["annotate", log, "-o", target, *RANDOM, "--prompt", "road", "--max-frames", "2"]
    capsys.readouterr()
    assert main(args) == 2  # OutputExistsError is a UsageError
    err = capsys.readouterr().err
    assert target in err and "exists" in err
    assert _object_bytes(s3_store, target) == b"not an annotation"

    assert main([*args, "--overwrite"]) == 0
    replaced = _download(s3_store, target, tmp_path / "replaced.mcap")
    assert replaced.read_bytes() != b"not an annotation"
    assert AnnotatedLog.open(replaced).provenance.command == "annotate"
    assert s3_store.pending_uploads(bucket) == []


def test_a_failure_mid_job_leaves_no_object_no_upload_and_no_temporary(remote, s3_store, monkeypatch):
    bucket, log, _, _ = remote
    out, rrd = f"s3://{bucket}/failed/s.otas.mcap", f"s3://{bucket}/failed/s.rrd"
    seen: list[int] = []

    def broken(pipeline, window, batch_size):
        seen.append(len(window))
        raise RuntimeError("the model loop broke")

    monkeypatch.setattr(annotate_job, "_annotated", broken)
    before = _temp_folders("otas-logs-upload-")
    made = _made_temp_folders(monkeypatch, "otas-logs-upload-")
    args = ["annotate", log, "-o", out, "--rrd", rrd, *RANDOM, "--prompt", "road", "--max-frames", "2"]
    assert main(args) == 1
    assert seen, "the failure point was never reached: the test does not test a mid-job failure"
    assert len(made) == 2 and not any(p.exists() for p in made)  # one per output, both removed
    assert not any(k.startswith("failed/") for k in s3_store.keys(bucket))
    assert s3_store.pending_uploads(bucket) == []
    assert _temp_folders("otas-logs-upload-") <= before


def test_prompt_reads_a_remote_annotated_log(remote, s3_store):
    bucket, _, annotated, _ = remote
    out = f"s3://{bucket}/out/s.prompt.mcap"
    assert main(["prompt", annotated, "-o", out, *RANDOM[:5], "--prompt", "gravel"]) == 0
    assert "out/s.prompt.mcap" in s3_store.keys(bucket)
    assert s3_store.pending_uploads(bucket) == []


def test_map_then_query_on_remote_objects(remote, s3_store):
    bucket, log, _, _ = remote
    mapped = f"s3://{bucket}/out/s.map.mcap"
    scored, ply = f"s3://{bucket}/out/q.mcap", f"s3://{bucket}/out/q.ply"
    map_args = ["map", log, "-o", mapped, *RANDOM, "--prompt", "tree", "--stride", "4"]
    assert main([*map_args, "--set", "alignment.grid_size=8"]) == 0
    assert "out/s.map.mcap" in s3_store.keys(bucket)
    assert main(["query", mapped, *RANDOM[:5], "--prompt", "road", "-o", scored, "--ply", ply]) == 0
    keys = s3_store.keys(bucket)
    assert "out/q.mcap" in keys and "out/q.ply" in keys
    assert _object_bytes(s3_store, ply).startswith(b"ply")
    assert s3_store.pending_uploads(bucket) == []


# -- refusals and staged copies --------------------------------------------------------------------


@pytest.mark.parametrize("where", ["input", "output"])
def test_a_url_with_credentials_is_refused_without_repeating_them(where, remote, sample_bag, capsys):
    bucket, _, _, _ = remote
    secret_url = f"s3://AKIAXXX:secretvalue@{bucket}/k.mcap"
    if where == "input":
        args = ["info", secret_url]
    else:
        args = ["annotate", str(sample_bag), "-o", secret_url, *RANDOM, "--prompt", "road"]
    capsys.readouterr()
    assert main(args) == 2
    captured = capsys.readouterr()
    assert "credentials" in captured.err
    assert "secretvalue" not in captured.err + captured.out
    assert "AKIAXXX" not in captured.err + captured.out


def test_a_remote_ros1_bag_is_staged_and_released(remote, s3_store, sample_ros1_bag, capsys, monkeypatch):
    bucket, _, _, _ = remote
    bag = s3_store.put(sample_ros1_bag, f"s3://{bucket}/logs/x.bag")
    staging.release_staged()  # nothing staged by an earlier test stands in for this one's copy
    before = _temp_folders("otas-logs-staged-")
    made = _made_temp_folders(monkeypatch, "otas-logs-staged-")
    capsys.readouterr()
    assert main(["frames", bag, "--max-frames", "2"]) == 0
    err = capsys.readouterr().err
    assert bag in err and "copied to a temporary local file" in err
    assert len(made) == 1 and not made[0].exists()
    assert _temp_folders("otas-logs-staged-") <= before
    assert main(["frames", bag, "--max-frames", "1"]) == 0  # staged again, not a removed copy reused


def test_the_viewer_hint_of_a_bucket_output_says_to_download_it():
    from pathlib import Path

    from otas_logs.cli.options import viewer_command
    from otas_logs.storage.urls import ObjectUrl

    assert viewer_command(Path("out/run.rrd")) == "rerun out/run.rrd"
    assert viewer_command(ObjectUrl("https://host/run.rrd")) == "rerun https://host/run.rrd"
    assert "download" in viewer_command(ObjectUrl("s3://b/run.rrd"))


def test_eval_of_a_dataset_folder_given_as_a_url_is_one_line_and_exit_2(capsys):
    assert main(["eval", "s3://bucket/orfd/", "--format", "orfd", "--weights", "random"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.count("\n") == 0 and "s3://bucket/orfd/" in err and "--format orfd reads a dataset folder" in err
    )
