"""label's dataset formats read back by the tool their users read them with: datumaro (COCO, CVAT
for images 1.1), in its own venv (it pins OpenCV below 5; ``make test`` builds it). pycocotools'
decoding of the COCO RLE is tested in test_label, supervision's of the YOLO labels in
sinks/test_yolo_seg."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from otas_logs.sinks.cvat_xml import mask_rle
from tests.jobs._mcap import label_dataset

ROOT = Path(__file__).resolve().parents[2]
DATUMARO = ROOT / ".venv-datumaro" / "bin" / "python"
NAMES = ("road", "tree")


@pytest.fixture(scope="module")
def dataset(sample_bag, tmp_path_factory):
    out = label_dataset(
        sample_bag, tmp_path_factory.mktemp("formats"), "--stride", "3", "--format", "png,coco,cvat"
    )
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    return out, rows


def _datumaro(path: str, fmt: str, cwd: Path, tmp_path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    if not DATUMARO.exists():
        pytest.fail(f"{DATUMARO} is missing: `make test` builds the datumaro venv")
    out = tmp_path / "masks.npz"
    script = str(ROOT / "tests" / "_datumaro_read.py")
    done = subprocess.run(
        [str(DATUMARO), script, path, fmt, str(out)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    with np.load(out) as masks:
        return json.loads(done.stdout.splitlines()[-1]), {k: masks[k] for k in masks.files}


def _assert_masks_equal(rows: list[dict], root: Path, masks: dict[str, np.ndarray], key) -> None:
    for row in rows:
        png = cv2.imread(str(root / row["mask"]), cv2.IMREAD_UNCHANGED)
        for index, name in enumerate(NAMES):
            truth = png == index + 1
            got = masks.get(key(row, name), np.zeros_like(truth))
            assert got.shape == truth.shape and np.array_equal(got, truth), (row["image"], name)


def test_datumaro_imports_the_cvat_xml_with_the_masks_of_the_pngs(dataset, tmp_path):
    root, rows = dataset
    info, masks = _datumaro("cvat/sample.xml", "cvat", root, tmp_path)  # image names: from the dataset
    assert info["items"] == len(rows) == 4 and info["names"] == list(NAMES)
    assert sorted(r["image"].removesuffix(".jpg") for r in rows) == info["ids"]
    _assert_masks_equal(rows, root, masks, lambda row, name: f"{row['image'].removesuffix('.jpg')}|{name}")


def test_datumaro_imports_the_coco_file_with_the_masks_of_the_pngs(dataset, tmp_path):
    root, rows = dataset
    layout = tmp_path / "coco"  # datumaro's COCO layout: annotations/instances_<subset>.json, images/
    (layout / "annotations").mkdir(parents=True)
    (layout / "images").mkdir()
    shutil.copy(root / "coco" / "sample.json", layout / "annotations" / "instances_sample.json")
    info, masks = _datumaro(str(layout), "coco_instances", tmp_path, tmp_path)
    assert info["items"] == len(rows) and info["names"] == list(NAMES)
    _assert_masks_equal(rows, root, masks, lambda row, name: f"{row['image'].removesuffix('.jpg')}|{name}")


def test_cvat_rle_runs_start_with_background_over_the_bounding_box():
    mask = np.zeros((5, 6), bool)
    mask[1:3, 2:5] = True
    mask[2, 3] = False
    runs, box = mask_rle(mask)
    assert box == (2, 1, 3, 2) and runs == [0, 4, 1, 1]
    edge = np.zeros((2, 2), bool)
    edge[0, 1] = edge[1, 0] = True
    assert mask_rle(edge) == ([1, 2, 1], (0, 0, 2, 2))


def test_label_studio_tasks_decode_to_the_pngs_and_match_the_labeling_config(sample_bag, tmp_path):
    from xml.etree import ElementTree

    from label_studio_converter.brush import decode_rle

    out = label_dataset(sample_bag, tmp_path, "--stride", "4", "--format", "labelstudio")
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    tasks = json.loads((out / "label_studio" / "sample.json").read_text())
    assert len(tasks) == len(rows) == 3
    config = ElementTree.fromstring((out / "label_studio.xml").read_text())
    brush = config.find("BrushLabels")
    assert brush is not None and [label.get("value") for label in brush] == list(NAMES)
    image = config.find("Image")
    assert image is not None and image.get("value") == "$image"
    for task, row in zip(tasks, rows, strict=True):
        assert (
            task["data"]["image"] == "/data/local-files/?d=" + row["image"] and (out / row["image"]).is_file()
        )
        png = cv2.imread(str(out / row["mask"]), cv2.IMREAD_UNCHANGED)
        (prediction,) = task["predictions"]
        seen = set()
        for result in prediction["result"]:
            assert (result["from_name"], result["to_name"], result["type"]) == (
                brush.get("name"),
                image.get("name"),
                "brushlabels",
            )
            (name,) = result["value"]["brushlabels"]
            seen.add(name)
            h, w = result["original_height"], result["original_width"]
            rgba = np.reshape(decode_rle(result["value"]["rle"]), (h, w, 4))
            assert np.array_equal(rgba[..., 3] > 0, png == NAMES.index(name) + 1), name
        assert seen == {n for i, n in enumerate(NAMES) if (png == i + 1).any()}
