"""`otas-logs label` on hostile names and shared folders: nothing outside the job's own files is lost."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from otas_logs.cli import main
from tests.jobs._mcap import CAMERA, RANDOM

CLASSES = '[[class]]\nname = "road"\nprompts = ["road"]\n'


@pytest.fixture(scope="module")
def classes(tmp_path_factory):
    path = tmp_path_factory.mktemp("classes") / "classes.toml"
    path.write_text(CLASSES)
    return path


def _label(inputs, out, classes, *extra):
    return main(["label", *map(str, inputs), "-o", str(out), "--classes", str(classes), *RANDOM, *extra])


def _user_files(folder: Path) -> dict[str, str]:
    files = {"notes.txt": "mine", "photos/cat.jpg": "meow", ".config/x": "keep"}
    for rel, text in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text)
    return files


def _survived(folder: Path, files: dict[str, str]) -> bool:
    return all((folder / rel).is_file() and (folder / rel).read_text() == text for rel, text in files.items())


def _rows(dataset: Path) -> list[dict]:
    return [json.loads(line) for line in (dataset / "manifest.jsonl").read_text().splitlines()]


def test_dot_names_cannot_delete_the_dataset_or_the_current_folder(
    sample_bag, classes, tmp_path, monkeypatch
):
    logs = tmp_path / "in"
    logs.mkdir()
    for name in ("a.mcap", "...mcap", "..mcap"):  # stems "a", ".." and "."
        (logs / name).write_bytes(sample_bag.read_bytes())
    home = tmp_path / "home"
    home.mkdir()
    files = _user_files(home)
    monkeypatch.chdir(home)
    inputs = [logs / "a.mcap", logs / "...mcap", logs / "..mcap"]
    assert _label(inputs, ".", classes, "--stride", "6") == 0
    assert _survived(home, files) and _survived(tmp_path / "home", files)
    job = json.loads((home / "job.json").read_text())["logs"]
    assert {s: e["status"] for s, e in job.items()} == {"a": "done", "__": "done", "_": "done"}
    rows = _rows(home)
    assert sorted({r["log"] for r in rows}) == ["_", "__", "a"] and len(rows) == 6
    assert all((home / r["image"]).is_file() and (home / r["mask"]).is_file() for r in rows)


def test_log_names_are_safe_file_names_and_unique(tmp_path):
    from otas_logs.errors import UsageError
    from otas_logs.jobs.label import _stems
    from otas_logs.jobs.label_dataset import owned, safe_stem
    from otas_logs.jobs.label_log import LogTask

    names = (".", "..", "...", ".hidden", "", "run 1.v2", "a\\b", "c:d", "\x1b[1m")
    assert [safe_stem(n) for n in names] == [
        "_",
        "__",
        "___",
        "_hidden",
        "_",
        "run 1.v2",
        "a_b",
        "c_d",
        "_[1m",
    ]
    long_a, long_b = safe_stem("x" * 250 + "a"), safe_stem("x" * 250 + "b")
    assert long_a != long_b and len(long_a.encode()) <= 200 and safe_stem(long_a) == long_a
    for name in ("a/Run.mcap", "b/run.mcap", "a/c:d.mcap", "b/c_d.mcap"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    with pytest.raises(UsageError, match="share the name 'run'"):  # one folder on a case-blind file system
        _stems([tmp_path / "a/Run.mcap", tmp_path / "b/run.mcap"])
    with pytest.raises(UsageError, match="share the name 'c_d'"):
        _stems([tmp_path / "a/c:d.mcap", tmp_path / "b/c_d.mcap"])
    with pytest.raises(UsageError, match="not a safe log name"):
        LogTask(Path("x.mcap"), "..", Path("/tmp"), None, None, None)  # type: ignore[arg-type]
    # a damaged job.json cannot make --overwrite delete outside the log's own paths
    assert owned("..", {"status": "done"}) == []
    assert owned("x", {"outputs": ["../../home", "images", "images/x"]}) == ["images/x"]


def test_overwrite_removes_only_what_the_job_wrote(sample_bag, classes, tmp_path):
    out = tmp_path / "ds"
    assert _label([sample_bag], out, classes, "--stride", "6") == 0
    files = _user_files(out)
    mine = {"images/keep.jpg": "a", "masks/other/keep.png": "b", ".job/keep.txt": "c", "coco/x.json": "d"}
    for rel, text in mine.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    assert _label([sample_bag], out, classes, "--stride", "4", "--overwrite") == 0
    assert _survived(out, files) and _survived(out, mine)
    assert sorted(p.name for p in (out / "images" / "sample").iterdir()) == sorted(
        Path(r["image"]).name for r in _rows(out)
    )
    assert len(_rows(out)) == 3


def test_a_folder_that_is_not_a_dataset_is_not_written_over(sample_bag, classes, tmp_path, capsys):
    out = tmp_path / "project"
    out.mkdir()
    (out / "classes.json").write_text("the user's own")
    assert _label([sample_bag], out, classes) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("warning:")]
    expected = f"error: {out / 'classes.json'}: exists, and {out} has no job.json (not a label dataset); "
    assert err == [expected + "move it away or use another -o"]
    assert (out / "classes.json").read_text() == "the user's own" and not (out / "job.json").exists()


def test_a_target_the_job_did_not_write_fails_that_log_only(sample_bag, classes, tmp_path, capsys):
    logs = tmp_path / "in"
    logs.mkdir()
    for name in ("a.mcap", "b.mcap"):
        (logs / name).write_bytes(sample_bag.read_bytes())
    out = tmp_path / "ds"
    assert _label([logs / "a.mcap"], out, classes, "--stride", "6") == 0
    (out / "images" / "b").mkdir()
    (out / "images" / "b" / "keep.jpg").write_text("the user's")
    capsys.readouterr()
    assert _label([logs / "a.mcap", logs / "b.mcap"], out, classes, "--stride", "6") == 1
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("error: 1 of 1 logs failed: b")
    assert (out / "images" / "b" / "keep.jpg").read_text() == "the user's"
    job = json.loads((out / "job.json").read_text())["logs"]
    assert job["a"]["status"] == "done" and "was not written by this job" in job["b"]["error"]
    assert {r["log"] for r in _rows(out)} == {"a"}


def test_an_interrupted_publish_is_redone(sample_bag, classes, tmp_path, monkeypatch):
    from otas_logs.jobs import label_dataset

    out = tmp_path / "ds"
    real = os.replace

    def crash_after_the_images(source, target):
        real(source, target)
        if Path(target) == out / "images" / "sample":  # job.json records the outputs before this
            raise KeyboardInterrupt

    monkeypatch.setattr(label_dataset.os, "replace", crash_after_the_images)
    assert _label([sample_bag], out, classes, "--stride", "6") == 130
    monkeypatch.setattr(label_dataset.os, "replace", real)
    assert (out / "images" / "sample").is_dir() and not (out / "masks" / "sample").exists()
    assert _label([sample_bag], out, classes, "--stride", "6") == 0
    rows = _rows(out)
    assert len(rows) == 2 and all((out / r["image"]).is_file() and (out / r["mask"]).is_file() for r in rows)
    assert len(list((out / "images" / "sample").iterdir())) == 2


def _same_imports() -> dict[str, str]:
    """For a child process that imports the otas_logs this test does (run it outside the repo:
    ``python -c`` puts its folder first)."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


_HOLD = """
import sys
from pathlib import Path
from otas_logs.jobs.label_dataset import dataset_lock
with dataset_lock(Path(sys.argv[1])):
    print("locked", flush=True)
    sys.stdin.read()
"""


def test_a_second_run_on_a_dataset_is_refused_and_a_dead_runs_lock_is_not_stale(
    sample_bag, classes, tmp_path, capsys
):
    out = tmp_path / "ds"
    env = _same_imports()
    hold = [sys.executable, "-c", _HOLD, str(out)]
    pipes = {"stdin": subprocess.PIPE, "stdout": subprocess.PIPE, "text": True}
    other = subprocess.Popen(hold, **pipes, env=env, cwd=tmp_path)
    try:
        assert other.stdout.readline() == "locked\n"
        assert _label([sample_bag], out, classes, "--stride", "6") == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert (
            err == f"error: {out}: another label run is writing this dataset; wait for it or use another -o"
        )
        assert not (out / "job.json").exists()
    finally:
        other.kill()  # dies holding the lock
        other.wait()
    assert _label([sample_bag], out, classes, "--stride", "6") == 0


_LIMITED = """
import resource, sys
from otas_logs.cli import main
resource.setrlimit(resource.RLIMIT_FSIZE, (512, 512))
sys.exit(main(sys.argv[1:]))
"""


def test_job_files_are_written_whole_or_not_at_all(sample_bag, classes, tmp_path):
    out = tmp_path / "ds"
    args = ["label", str(sample_bag), "-o", str(out), "--classes", str(classes), *RANDOM]
    env = _same_imports()
    done = subprocess.run(
        [sys.executable, "-c", _LIMITED, *args],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines()[-1] == f"error: {out / 'job.json'}: cannot write (File too large)"
    assert sorted(p.name for p in out.iterdir()) == [".label.lock"]  # no .partial, no half job.json


def _repeat_stamps(src: Path, dst: Path) -> None:
    """The colour frames' header stamps and log times in threes: frames 3k, 3k+1 and 3k+2 share
    frame 3k's (CDR: sec and nanosec at bytes 4..12). The reader then synchronises on log time (the
    stamps repeat), which repeats too: the frames still share their stamps."""
    with open(src, "rb") as a, open(dst, "wb") as b:
        reader, writer = make_reader(a), Writer(b)
        writer.start(profile="ros2")
        ids, index, stamp, log_time = {}, 0, b"", 0
        for schema, channel, message in reader.iter_messages():
            data, logged = bytes(message.data), message.log_time
            if channel.topic == CAMERA:
                stamp, log_time = (data[4:12], logged) if index % 3 == 0 else (stamp, log_time)
                data, logged, index = data[:4] + stamp + data[12:], log_time, index + 1
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, sid)
            writer.add_message(ids[channel.id], logged, data, logged)
        writer.finish()


def test_frames_sharing_a_stamp_get_files_of_their_own(sample_bag, classes, tmp_path):
    log = tmp_path / "repeats.mcap"
    _repeat_stamps(sample_bag, log)
    out = tmp_path / "ds"
    assert _label([log], out, classes, "--format", "png,coco", "--stride", "2") == 0  # frames 0 2 4 ..
    rows = _rows(out)
    assert len({r["stamp_ns"] for r in rows}) == 4 and len(rows) == 6
    images, masks = [r["image"] for r in rows], [r["mask"] for r in rows]
    assert len(set(images)) == len(set(masks)) == 6
    assert sorted(f"images/repeats/{p.name}" for p in (out / "images/repeats").iterdir()) == sorted(images)
    assert sorted(f"masks/repeats/{p.name}" for p in (out / "masks/repeats").iterdir()) == sorted(masks)
    coco = json.loads((out / "coco" / "repeats.json").read_text())
    assert [i["file_name"] for i in coco["images"]] == images
    assert len({i["id"] for i in coco["images"]}) == 6


@pytest.mark.parametrize("kind", ["loop", "dangling", "file"])
def test_a_dataset_path_that_cannot_be_a_folder_is_one_line(sample_bag, classes, tmp_path, capsys, kind):
    # before: a symlink loop ended in "internal error: RuntimeError: Symlink loop"
    target = tmp_path / "out"
    if kind == "loop":
        target.symlink_to(target)
    elif kind == "dangling":
        target.symlink_to(tmp_path / "nowhere")
    else:
        target.write_text("not a dataset")
    code = main(["label", str(sample_bag), "-o", str(target), "--classes", str(classes), *RANDOM])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert code == 2 and errors == [
        f"error: {target}: the dataset must be a folder"
        + (" (a symlink loop, or a link to nothing)" if kind != "file" else "")
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
