"""Evaluation datasets written by the tests in the ORFD and RELLIS-3D layouts, and a log."""

from __future__ import annotations

import typing

import cv2
import numpy as np
import pytest

from otas_logs.errors import InputLogError, InputNotFoundError
from otas_logs.eval.datasets import RELLIS_INPUT_PX, RELLIS_ONTOLOGY, orfd_protocol, rellis_protocol


def _orfd(root, frames=2, size=(24, 32)):
    seq = root / "testing" / "y0613_1242"
    (seq / "image_data").mkdir(parents=True)
    (seq / "gt_image").mkdir()
    truths = []
    for i in range(frames):
        stamp = 1623561000000 + i
        rgb = np.full((*size, 3), 40 * i, np.uint8)
        gt = np.zeros((*size, 3), np.uint8)
        gt[size[0] // 2 :, : size[1] // 2 + i] = 255  # traversable: white
        gt[: size[0] // 4] = 128  # sky: grey, not traversable
        cv2.imwrite(str(seq / "image_data" / f"{stamp}.png"), rgb)
        cv2.imwrite(str(seq / "gt_image" / f"{stamp}_fillcolor.png"), gt)
        truths.append((gt[..., 0] > 200).astype(np.uint8))
    return seq, truths


def test_orfd_ground_truth_is_traversable_vs_rest(tmp_path):
    _, truths = _orfd(tmp_path)
    protocol = orfd_protocol(tmp_path, "testing")
    samples = list(protocol.samples)
    assert protocol.class_names == ("rest", "traversable") and protocol.reported == ("traversable",)
    assert [s.truth.tolist() for s in samples] == [t.tolist() for t in truths]
    c = protocol.prompts.classes[0]
    assert (c.positives, c.negatives, c.threshold) == (
        ("gravel", "road", "dirt"),
        ("sky", "grass", "forest"),
        0.5,
    )
    assert protocol.predicted_classes(np.array([0, 1, 2])).tolist() == [0, 1, 1]


def test_malformed_orfd_datasets_name_the_file(tmp_path):
    seq, _ = _orfd(tmp_path)
    with pytest.raises(InputNotFoundError, match="validation"):
        orfd_protocol(tmp_path, "validation")
    gt = next((seq / "gt_image").iterdir())
    cv2.imwrite(str(gt), np.zeros((10, 10, 3), np.uint8))  # size mismatch
    with pytest.raises(InputLogError, match=gt.name):
        list(orfd_protocol(tmp_path, "testing").samples)
    gt.unlink()
    with pytest.raises(InputLogError, match=f"{gt.name}: missing ground truth"):
        orfd_protocol(tmp_path, "testing")


def test_rellis_ids_map_to_the_ontology_and_void_is_ignored(tmp_path):
    seq = tmp_path / "00000"
    (seq / "pylon_camera_node").mkdir(parents=True)
    (seq / "pylon_camera_node_label_id").mkdir()
    ids = np.array([[0, 1, 3], [34, 6, 19]], np.uint8)
    cv2.imwrite(
        str(seq / "pylon_camera_node" / "frame000000-1581624652_750.jpg"), np.zeros((2, 3, 3), np.uint8)
    )
    cv2.imwrite(str(seq / "pylon_camera_node_label_id" / "frame000000-1581624652_750.png"), ids)
    (tmp_path / "test.lst").write_text(
        "00000/pylon_camera_node/frame000000-1581624652_750.jpg "
        "00000/pylon_camera_node_label_id/frame000000-1581624652_750.png\n"
    )
    protocol = rellis_protocol(tmp_path, "test")
    (sample,) = list(protocol.samples)
    names = list(RELLIS_ONTOLOGY.values())
    # the paper's ablation input: image and ids squashed to 1024 x 1024 (ids by nearest neighbour)
    assert (
        RELLIS_INPUT_PX == 1024 and sample.rgb.shape == (1024, 1024, 3) and sample.truth.shape == (1024, 1024)
    )
    centres = sample.truth[[256, 768]][:, [170, 512, 853]]
    assert centres[0, 0] == 255
    assert [names[i] for i in centres.reshape(-1)[1:]] == ["dirt", "grass", "rubble", "water", "bush"]
    assert set(np.unique(sample.truth)) == set(np.unique(centres))  # no mixed ids at block edges
    assert protocol.reported == ("dirt", "water", "asphalt", "bush", "mud", "rubble")
    assert {c.negatives for c in protocol.prompts.classes} == {("thing",)}
    assert {c.threshold for c in protocol.prompts.classes} == {0.8}
    assert protocol.predicted_classes(np.array([0, 1, 5])).tolist() == [254, 0, 4]
    (tmp_path / "val.lst").write_text("00000/pylon_camera_node/missing.jpg 00000/x.png\n")
    with pytest.raises(InputLogError, match=r"missing\.jpg: missing"):
        rellis_protocol(tmp_path, "val")


class _KnownPredictions:
    """Stands in for Otas2D: every frame's labels are given, so the metrics are known."""

    labels: typing.ClassVar[list] = []

    def __init__(self, *args, **kwargs):
        pass

    def run(self, images):
        from types import SimpleNamespace

        out = [SimpleNamespace(labels=self.labels.pop(0)) for _ in images]
        return SimpleNamespace(segmentations=out)


def test_orfd_and_rellis_runs_score_known_predictions(tmp_path, monkeypatch, random_encoders):
    from otas_logs.config import load_preset
    from otas_logs.jobs import evaluate as job

    monkeypatch.setattr(job, "Otas2D", _KnownPredictions)
    _, truths = _orfd(tmp_path / "orfd", frames=2, size=(4, 4))
    predicted = [np.zeros((4, 4), np.uint8), np.ones((4, 4), np.uint8)]  # none, then everything traversable
    _KnownPredictions.labels = [p.copy() for p in predicted]
    run = job.evaluate(
        orfd_protocol(tmp_path / "orfd", "testing"),
        load_preset("small", refine=False),
        random_encoders,
        config="known",
        dataset="orfd",
    )
    (m,) = run.metrics
    t0, t1 = truths[0].astype(bool), truths[1].astype(bool)
    assert (m.tp, m.fp, m.fn) == (int(t1.sum()), int((~t1).sum()), int(t0.sum()))
    assert m.pooled["iou"] == t1.sum() / (16 + t0.sum()) and m.frames_present == 2  # TP + FP + FN = 16 + FN
    assert m.per_frame_mean["iou"] == (0 + t1.sum() / 16) / 2

    seq = tmp_path / "rellis" / "00000"
    (seq / "pylon_camera_node").mkdir(parents=True)
    (seq / "pylon_camera_node_label_id").mkdir()
    cv2.imwrite(str(seq / "pylon_camera_node" / "f.jpg"), np.zeros((2, 2, 3), np.uint8))
    cv2.imwrite(str(seq / "pylon_camera_node_label_id" / "f.png"), np.array([[1, 1], [6, 0]], np.uint8))
    names = list(RELLIS_ONTOLOGY.values())
    dirt, water = names.index("dirt") + 1, names.index("water") + 1  # OTAS labels are class index + 1
    block = np.ones((512, 512), np.uint8)  # the protocol scores at 1024 x 1024: each pixel a block
    _KnownPredictions.labels = [np.kron(np.array([[dirt, water], [water, dirt]], np.uint8), block)]
    run = job.evaluate(
        rellis_protocol(tmp_path / "rellis", "test"),
        load_preset("small", refine=False),
        random_encoders,
        config="known",
        dataset="rellis",
    )
    scored = {m.name: tuple(v // 512**2 for v in (m.tp, m.fp, m.fn)) for m in run.metrics}
    assert scored["dirt"] == (1, 0, 1) and scored["water"] == (1, 1, 0)  # the void pixel counts nowhere
    assert scored["mud"] == (0, 0, 0) and np.isnan(
        next(m for m in run.metrics if m.name == "mud").pooled["iou"]
    )


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"300": "road"}, "class 'road' has id '300'; ids are integers 0..254"),  # was an IndexError
        ({"255": "road"}, "class 'road' has id '255'"),  # the ignore id
        ({"-5": "road"}, "class 'road' has id '-5'"),  # was class 251
        ({"road": "-5"}, "class 'road' has id '-5'"),
        ({"road": "x"}, "class 'road' has id 'x'"),
        ({"1": "road", "01": "grass"}, "id 01 names two classes"),
    ],
)
def test_semantic_class_ids_must_be_label_values(sample_bag, tmp_path, table, message):
    from otas_logs.eval.datasets import log_classes
    from tests._stored import rewrite_mcap

    def edit(name, values):
        return table if name == "semantic_classes" else values

    damaged = rewrite_mcap(sample_bag, tmp_path / "ids.mcap", metadata=edit)
    with pytest.raises(InputLogError, match=rf"^{damaged}: semantic_classes metadata: {message}"):
        log_classes(damaged)
