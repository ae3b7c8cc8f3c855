"""YOLO segmentation labels, read back with supervision (a reader Ultralytics users use)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import supervision as sv

from otas_logs.cli import main
from otas_logs.sinks.yolo_seg import data_yaml, mask_polygons, yolo_lines

H, W = 60, 80


def _labels() -> np.ndarray:
    labels = np.zeros((H, W), np.uint8)
    labels[10:50, 10:60] = 1
    labels[20:30, 20:30] = 0  # a hole in road
    labels[35:45, 40:50] = 2  # tree inside road: another hole of road
    labels[2, 2] = 1  # a speck of road
    labels[5:8, 70:78] = 2
    labels[55:58, 0:3] = 255  # ignore: never a region
    return labels


def _read_back(tmp_path, labels: np.ndarray, names: list[str]) -> sv.Detections:
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "x.jpg"), np.zeros((*labels.shape, 3), np.uint8))
    (tmp_path / "labels" / "x.txt").write_text("\n".join(yolo_lines(labels, len(names))) + "\n")
    (tmp_path / "data.yaml").write_text(data_yaml(names))
    dataset = sv.DetectionDataset.from_yolo(
        images_directory_path=str(tmp_path / "images"),
        annotations_directory_path=str(tmp_path / "labels"),
        data_yaml_path=str(tmp_path / "data.yaml"),
        force_masks=True,
    )
    assert dataset.classes == names and len(dataset) == 1
    return next(iter(dataset))[2]


def test_regions_come_back_pixel_for_pixel_with_their_holes_and_without_specks(tmp_path):
    labels = _labels()
    detections = _read_back(tmp_path, labels, ["road", "tree"])
    for class_index in (0, 1):
        mask = detections.mask[detections.class_id == class_index].any(axis=0)
        truth = labels == class_index + 1
        truth[2, 2] = False  # the speck is dropped
        assert np.array_equal(mask, truth), class_index
    road = detections.mask[detections.class_id == 0].any(axis=0)
    assert not road[25, 25] and not road[40, 45]  # both holes stay holes
    assert len(detections) == 3  # road (one polygon, holes joined in), two tree regions


def test_specks_and_holes_below_the_area_are_dropped_and_filled():
    blob = np.zeros((20, 20), bool)
    blob[2:18, 2:18] = True
    blob[9, 9] = False  # a one-pixel hole
    (polygon,) = mask_polygons(blob)
    filled = np.zeros((20, 20), np.uint8)
    cv2.fillPoly(filled, [polygon.astype(np.int32)], 1)
    assert filled[9, 9] == 1  # filled in
    assert mask_polygons(np.eye(3, dtype=bool)) == []  # three pixels: a speck
    assert yolo_lines(np.zeros((5, 5), np.uint8), 2) == []


def test_data_yaml_names_the_classes_from_zero():
    import yaml

    text = data_yaml(["road", 'a "tree"'])
    assert yaml.safe_load(text) == {"train": "images", "val": "images", "names": {0: "road", 1: 'a "tree"'}}


@pytest.mark.parametrize("fmt", ["png,yolo"])
def test_label_writes_yolo_labels_beside_the_images(sample_bag, tmp_path, fmt):
    classes = tmp_path / "classes.toml"
    classes.write_text(
        '[[class]]\nname = "road"\nprompts = ["road"]\n[[class]]\nname = "tree"\nprompts = ["tree"]\n'
    )
    dataset = tmp_path / "ds"
    args = ["label", str(sample_bag), "-o", str(dataset), "--classes", str(classes), "--format", fmt]
    assert main([*args, "--weights", "random", "--device", "cpu", "--no-refine", "--stride", "4"]) == 0
    rows = [json.loads(line) for line in (dataset / "manifest.jsonl").read_text().splitlines()]
    assert len(rows) == 3
    read = sv.DetectionDataset.from_yolo(
        images_directory_path=str(dataset / "images" / "sample"),
        annotations_directory_path=str(dataset / "labels" / "sample"),
        data_yaml_path=str(dataset / "data.yaml"),
        force_masks=True,
    )
    assert read.classes == ["road", "tree"] and len(read) == 3
    by_name = {path.rsplit("/", 1)[-1].removesuffix(".jpg"): det for path, _, det in read}
    for row in rows:
        mask = cv2.imread(str(dataset / row["mask"]), cv2.IMREAD_UNCHANGED)
        det = by_name[str(row["stamp_ns"])]
        for index, name in enumerate(("road", "tree")):
            ours = det.mask[det.class_id == index].any(axis=0) if len(det) else np.zeros_like(mask, bool)
            truth = mask == index + 1
            # only specks and pin holes (under 16 px) may differ: the random masks have a few
            assert (ours != truth).mean() < 0.01, name
    job = json.loads((dataset / "job.json").read_text())
    assert "labels/sample" in job["logs"]["sample"]["outputs"]
