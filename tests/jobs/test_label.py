"""`otas-logs label`: datasets from several logs, resumable, local and Ray backends."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from otas_logs.cli import main

MODELS = ["--weights", "random", "--device", "cpu", "--no-refine"]
CLASSES = (
    '[[class]]\nname = "road"\nprompts = ["road", "gravel"]\n[[class]]\nname = "tree"\nprompts = ["tree"]\n'
)


def _rewrite(src: Path, dst: Path, *, drop: str = "", chunk_size: int = 1 << 20) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as a, open(dst, "wb") as b:
        reader, writer = make_reader(a), Writer(b, chunk_size=chunk_size)
        writer.start(profile="ros2")
        ids = {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic == drop:
                continue
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, sid)
            writer.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()


@pytest.fixture(scope="module")
def logs(sample_bag, tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    (folder / "fine.mcap").write_bytes(sample_bag.read_bytes())
    _rewrite(sample_bag, folder / "small_chunks.mcap", chunk_size=64 * 1024)  # so a cut keeps whole chunks
    data = (folder / "small_chunks.mcap").read_bytes()
    (folder / "small_chunks.mcap").unlink()
    (folder / "cut.mcap").write_bytes(data[: int(len(data) * 0.6)])
    _rewrite(sample_bag, folder / "nodepth.mcap", drop="/camera/aligned_depth_to_color/image_raw")
    classes = tmp_path_factory.mktemp("classes") / "classes.toml"
    classes.write_text(CLASSES)
    return folder, classes


def _label(folder, classes, out, *extra):
    return main(["label", str(folder), "-o", str(out), "--classes", str(classes), *MODELS, *extra])


def _files(dataset: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(dataset)): p.read_bytes()
        for p in sorted(dataset.rglob("*"))
        if p.is_file() and p.name != "job.json"
    }


@pytest.fixture(scope="module")
def dataset(logs, tmp_path_factory):
    folder, classes = logs
    out = tmp_path_factory.mktemp("dataset") / "ds"
    assert _label(folder, classes, out, "--format", "png,coco", "--stride", "2") == 0
    return out


def test_the_dataset_files_agree_with_each_other(dataset):
    from pycocotools import mask as coco_mask

    job = json.loads((dataset / "job.json").read_text())
    assert {s: e["status"] for s, e in job["logs"].items()} == dict.fromkeys(
        ["cut", "fine", "nodepth"], "done"
    )
    assert job["logs"]["fine"]["frames"] == 6 and 0 < job["logs"]["cut"]["frames"] < 6
    assert job["logs"]["cut"]["warnings"]  # the truncation is reported
    rows = [json.loads(line) for line in (dataset / "manifest.jsonl").read_text().splitlines()]
    assert len(rows) == sum(e["frames"] for e in job["logs"].values())
    classes = json.loads((dataset / "classes.json").read_text())
    assert [c["name"] for c in classes["classes"]] == ["road", "tree"] and classes["ignore_id"] == 255
    assert (dataset / "labelmap.txt").read_text().splitlines()[1:] == [
        "background:0,0,0::",
        f"road:{','.join(map(str, classes['classes'][0]['color']))}::",
        f"tree:{','.join(map(str, classes['classes'][1]['color']))}::",
    ]
    cocos = {s: json.loads((dataset / "coco" / f"{s}.json").read_text()) for s in job["logs"]}
    for row in rows:
        mask = cv2.imread(str(dataset / row["mask"]), cv2.IMREAD_UNCHANGED)
        image = cv2.imread(str(dataset / row["image"]))
        assert mask.dtype == np.uint8 and mask.shape == image.shape[:2] == (row["height"], row["width"])
        assert set(np.unique(mask)) <= {0, 1, 2, 255}
        assert row["pixels"] == {"road": int((mask == 1).sum()), "tree": int((mask == 2).sum())}
        coco = cocos[row["log"]]
        image_id = next(i["id"] for i in coco["images"] if i["file_name"] == row["image"])
        for ann in (a for a in coco["annotations"] if a["image_id"] == image_id):
            decoded = coco_mask.decode(
                {**ann["segmentation"], "counts": ann["segmentation"]["counts"].encode()}
            )
            np.testing.assert_array_equal(decoded.astype(bool), mask == ann["category_id"])
        present = {a["category_id"] for a in coco["annotations"] if a["image_id"] == image_id}
        assert present == {c for c in (1, 2) if (mask == c).any()}


def test_an_interrupted_job_resumes_to_the_same_dataset(logs, dataset, tmp_path):
    from otas_logs.jobs import label as label_job

    folder, classes = logs
    out = tmp_path / "ds"
    real = label_job.label_log

    def interrupt_after_first(tasks):
        yield real(tasks[0])
        raise KeyboardInterrupt

    original = label_job.run_label_job

    def run(job, *, backend=None, on_result=None):
        return original(job, backend=interrupt_after_first, on_result=on_result)

    label_job.run_label_job = run
    try:
        assert _label(folder, classes, out, "--format", "png,coco", "--stride", "2") != 0  # Ctrl-C
    finally:
        label_job.run_label_job = original
    statuses = {s: e["status"] for s, e in json.loads((out / "job.json").read_text())["logs"].items()}
    assert sorted(statuses.values()) == ["done", "pending", "pending"]
    assert _label(folder, classes, out, "--format", "png,coco", "--stride", "2") == 0
    assert _files(out) == _files(dataset)


def test_a_changed_configuration_is_refused_without_overwrite(logs, dataset, tmp_path, capsys):
    folder, classes = logs
    out = tmp_path / "ds"
    assert _label(folder / "fine.mcap", classes, out, "--stride", "4") == 0
    capsys.readouterr()
    assert _label(folder / "fine.mcap", classes, out, "--stride", "3") == 2
    assert "another configuration" in capsys.readouterr().err
    assert _label(folder / "fine.mcap", classes, out, "--stride", "3", "--overwrite") == 0
    assert len((out / "manifest.jsonl").read_text().splitlines()) == 4


def test_a_failing_log_is_recorded_and_the_others_are_labelled(logs, tmp_path, capsys):
    folder, classes = logs
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a log")
    out = tmp_path / "ds"
    code = main(
        [
            "label",
            str(folder / "fine.mcap"),
            str(junk),
            "-o",
            str(out),
            "--classes",
            str(classes),
            *MODELS,
            "--stride",
            "4",
        ]
    )
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: 1 of 2 logs failed: junk")
    job = json.loads((out / "job.json").read_text())["logs"]
    assert job["fine"]["status"] == "done" and job["junk"]["status"] == "failed"
    assert str(junk) in job["junk"]["error"] and not (out / "images" / "junk").exists()


def test_inputs_are_files_folders_and_globs(logs, tmp_path):
    from otas_logs.errors import InputNotFoundError, UsageError
    from otas_logs.jobs.label import _stems, find_logs

    folder, _ = logs
    nested = tmp_path / "a" / "b"
    nested.mkdir(parents=True)
    (nested / "x.mcap").write_bytes(b"")
    (nested / "notes.txt").write_text("")
    bag2 = tmp_path / "a" / "rosbag2_run"
    bag2.mkdir()
    (bag2 / "metadata.yaml").write_text("")
    (bag2 / "rosbag2_run_0.db3").write_bytes(b"")
    assert find_logs([str(tmp_path / "a")]) == [(nested / "x.mcap").resolve(), bag2.resolve()]  # not its .db3
    assert [p.name for p in find_logs([str(folder / "*.mcap")])] == ["cut.mcap", "fine.mcap", "nodepth.mcap"]
    with pytest.raises(InputNotFoundError):
        find_logs([str(tmp_path / "none*.mcap")])
    with pytest.raises(UsageError, match="share the name"):
        _stems([Path("/a/run.mcap"), Path("/b/run.mcap")])


def test_the_ray_backend_writes_the_same_files(logs, dataset, tmp_path, local_ray):
    from otas_logs.jobs.label_backends import ray_tasks

    folder, classes = logs
    from otas_logs.jobs import label as label_job

    original = label_job.run_label_job
    label_job.run_label_job = lambda job, *, backend=None, on_result=None: original(
        job, backend=ray_tasks(None, num_cpus=2), on_result=on_result
    )
    try:
        assert _label(folder, classes, tmp_path / "ds", "--format", "png,coco", "--stride", "2") == 0
    finally:
        label_job.run_label_job = original
    assert _files(tmp_path / "ds") == _files(dataset)


def test_oracle_masks_match_the_ground_truth(sample_bag, cpu, tmp_path):
    from otas_logs.config import load_preset
    from otas_logs.jobs.label_log import LogTask, label_log
    from otas_logs.models.weights import WeightsSource
    from otas_logs.sample.scene import ROAD, SEMANTIC_CLASSES
    from otas_logs.stages.prompting import PALETTE, PromptClass, PromptSet
    from tests._bagdata import read_bag
    from tests.stages._oracle import oracle_encoders

    bag = read_bag(sample_bag)
    encoders = oracle_encoders(bag, cpu)
    others = tuple(c.name for c in SEMANTIC_CLASSES if c.name != "road")
    prompts = PromptSet((PromptClass("road", ("road",), others, 0.5, PALETTE[0]),), multi_class=True)
    task = LogTask(
        sample_bag, "s", tmp_path / "s", load_preset("small", refine=False), prompts, WeightsSource("random")
    )
    result = label_log(task, encoders)
    assert result.status == "done" and result.frames == 12, result.error
    pred, gt = [], []
    for path in sorted((tmp_path / "s" / "masks" / "s").glob("*.png")):
        pred.append(cv2.imread(str(path), cv2.IMREAD_UNCHANGED) == 1)
        gt.append(bag.semantic[int(path.stem)] == ROAD)
    iou = np.logical_and(pred, gt).sum() / np.logical_or(pred, gt).sum()
    assert iou >= 0.9, iou


def test_the_mcap_format_keeps_the_annotated_log(logs, tmp_path):
    from tests.jobs._mcap import raw

    folder, classes = logs
    out = tmp_path / "ds"
    assert _label(folder / "fine.mcap", classes, out, "--format", "mcap", "--stride", "4") == 0
    counts = {}
    for topic, *_ in raw(out / "annotated" / "fine.mcap"):
        counts[topic] = counts.get(topic, 0) + 1
    assert (
        counts["/otas/labels"] == 3
        and counts["/otas/road/mask"] == 3
        and counts["/camera/color/image_raw"] == 12
    )
    assert not (out / "coco").exists() and len(list((out / "masks" / "fine").glob("*.png"))) == 3


def test_ray_missing_is_explained(monkeypatch):
    import sys

    from otas_logs.errors import UsageError
    from otas_logs.jobs.label_backends import ray_tasks

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(UsageError, match=r"pip install 'otas-logs\[ray\]'"):
        ray_tasks(None)


def test_the_dataset_inside_the_input_folder_is_not_an_input(tmp_path):
    from otas_logs.jobs.label import find_logs

    (tmp_path / "a.mcap").write_bytes(b"")
    (tmp_path / "ds" / "annotated").mkdir(parents=True)
    (tmp_path / "ds" / "annotated" / "a.mcap").write_bytes(b"")
    assert find_logs([str(tmp_path)], exclude=tmp_path / "ds") == [(tmp_path / "a.mcap").resolve()]


def test_a_dead_worker_fails_its_log_not_the_job(tmp_path):
    from concurrent.futures.process import BrokenProcessPool

    from otas_logs.jobs.label_backends import _result_or_failure
    from otas_logs.jobs.label_log import LogTask

    def died():
        raise BrokenProcessPool("A process in the process pool was terminated abruptly")

    task = LogTask(tmp_path / "a.mcap", "a", tmp_path / "s", None, None, None)  # type: ignore[arg-type]
    result = _result_or_failure(died, task)
    assert (result.stem, result.status) == (
        "a",
        "failed",
    ) and "worker died: BrokenProcessPool" in result.error


def test_a_genuine_ros1_bag_is_labelled(sample_noetic_bag, tmp_path):
    classes = tmp_path / "classes.toml"
    classes.write_text(CLASSES)
    dataset = tmp_path / "ros1_dataset"
    assert _label(sample_noetic_bag, classes, dataset, "--stride", "6") == 0
    job = json.loads((dataset / "job.json").read_text())
    (entry,) = job["logs"].values()
    assert entry["status"] == "done" and entry["frames"] == 2
    assert len(list((dataset / "masks").rglob("*.png"))) == 2


def test_in_process_labelling_tells_the_callers_progress_of_each_frame(logs, tmp_path, capsys):
    """The in-process backend reports every labelled frame to the caller's progress factory
    (the CLI's tqdm bar); the library itself prints nothing."""
    import contextlib
    import functools

    import otas_logs

    folder, _classes = logs
    calls: list = []

    @contextlib.contextmanager
    def progress(total, what):
        calls.append(what)
        yield lambda: calls.append("frame")

    setup = otas_logs.resolve_models("small", refine=False, weights="random", device="cpu")
    job = otas_logs.LabelJob(
        inputs=(str(folder / "fine.mcap"),),
        dataset=tmp_path / "ds",
        preset=setup.preset,
        prompts=setup.prompts(["road"]),
        weights=setup.weights,
        stride=3,
    )
    report = otas_logs.run_label_job(
        job, backend=functools.partial(otas_logs.jobs.in_process, progress=progress)
    )
    assert not report.failed
    assert calls == ["label fine", "frame", "frame", "frame", "frame"]  # 12 frames, stride 3
    assert len((tmp_path / "ds" / "manifest.jsonl").read_text().splitlines()) == 4
    assert capsys.readouterr().err == ""


def test_each_log_has_a_contact_sheet_of_its_frames_and_masks(dataset):
    from otas_logs.formats.overlay import overlay_labels
    from otas_logs.sinks.contact_sheet import LEGEND_HEIGHT, cell_size, grid_shape, sample_indices

    job = json.loads((dataset / "job.json").read_text())
    rows = [json.loads(line) for line in (dataset / "manifest.jsonl").read_text().splitlines()]
    colors = [tuple(c["color"]) for c in json.loads((dataset / "classes.json").read_text())["classes"]]
    assert sorted(p.name for p in (dataset / "contact_sheets").iterdir()) == [
        f"{s}.png" for s in sorted(job["logs"])
    ]
    for stem, entry in job["logs"].items():
        assert f"contact_sheets/{stem}.png" in entry["outputs"]
        sheet = cv2.cvtColor(cv2.imread(str(dataset / "contact_sheets" / f"{stem}.png")), cv2.COLOR_BGR2RGB)
        mine = [r for r in rows if r["log"] == stem]
        shown = [mine[i] for i in sample_indices(len(mine))]
        first = cv2.imread(str(dataset / shown[0]["image"]))
        (width, height), (grid_rows, cols) = cell_size(first), grid_shape(len(shown))
        assert sheet.shape == (grid_rows * height + LEGEND_HEIGHT, cols * width, 3)
        image = cv2.cvtColor(cv2.imread(str(dataset / shown[-1]["image"])), cv2.COLOR_BGR2RGB)
        mask = cv2.imread(str(dataset / shown[-1]["mask"]), cv2.IMREAD_UNCHANGED)
        small = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        small_mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST)
        r, c = divmod(len(shown) - 1, cols)
        cell = sheet[r * height : (r + 1) * height, c * width : (c + 1) * width].astype(int)
        np.testing.assert_array_equal(cell, overlay_labels(small, small_mask, colors))
        for label, color in enumerate(colors, start=1):
            where = small_mask == label
            if where.any():  # the class colour is blended in half, exactly where its label is
                blend = (small[where].astype(int) + np.asarray(color)) / 2
                assert np.abs(cell[where] - blend).max() <= 1
        np.testing.assert_array_equal(cell[small_mask == 0], small[small_mask == 0])
        legend = sheet[grid_rows * height :].reshape(-1, 3)
        assert all((legend == np.asarray(color)).all(1).any() for color in colors)  # the swatches


def test_overwrite_and_reruns_keep_one_contact_sheet_per_log(sample_bag, tmp_path):
    folder = tmp_path / "logs"
    folder.mkdir()
    (folder / "one.mcap").write_bytes(sample_bag.read_bytes())
    classes = tmp_path / "classes.toml"
    classes.write_text(CLASSES)
    out = tmp_path / "ds"
    args = ("--stride", "6")
    assert _label(folder, classes, out, *args) == 0
    first = (out / "contact_sheets" / "one.png").read_bytes()
    assert _label(folder, classes, out, *args) == 0  # done: nothing redone
    assert _label(folder, classes, out, *args, "--overwrite") == 0
    assert [p.name for p in (out / "contact_sheets").iterdir()] == ["one.png"]
    assert (out / "contact_sheets" / "one.png").read_bytes() == first
    assert not (out / ".staging").exists()


def test_a_relative_dataset_is_written_by_workers_running_in_another_folder(
    sample_bag, tmp_path, monkeypatch
):
    """A worker (Ray's, a spawned process) may run in another folder than the job: a relative
    ``dataset`` once sent its staging paths there (FileNotFoundError: 'dataset/.staging/...')."""
    import os

    from otas_logs.jobs.label import LabelJob, run_label_job
    from otas_logs.jobs.label_log import label_log
    from otas_logs.jobs.setup import resolve_models

    setup = resolve_models("small", refine=False, weights="random", device="cpu")
    job = LabelJob(
        inputs=(str(sample_bag),),
        dataset=Path("ds"),
        preset=setup.preset,
        prompts=setup.prompts(["road"]),
        weights=setup.weights,
        stride=6,
    )
    (tmp_path / "job").mkdir()
    (tmp_path / "worker").mkdir()
    monkeypatch.chdir(tmp_path / "job")

    def elsewhere(tasks):  # each task run in the worker's folder, the job's own writes in its own
        for task in tasks:
            os.chdir(tmp_path / "worker")
            try:
                result = label_log(task)
            finally:
                os.chdir(tmp_path / "job")
            yield result

    report = run_label_job(job, backend=elsewhere)
    assert not report.failed and list((tmp_path / "worker").iterdir()) == []
    assert len((tmp_path / "job" / "ds" / "manifest.jsonl").read_text().splitlines()) == 2
