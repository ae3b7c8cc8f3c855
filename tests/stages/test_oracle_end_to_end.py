"""End to end on the sample bag with oracle encoders: the 2D road IoU against ground truth.

This is the test that catches transposed grids, off-by-one resampling and mask orientation bugs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from otas_logs.config import load_preset
from otas_logs.frames import FrameReader, same_size_batches
from otas_logs.models.protocols import DenseLanguageEncoder, TextEncoder, VisionEncoder
from otas_logs.sample.scene import ROAD, TREE
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.prompting import PromptClass, PromptSet
from tests._bagdata import read_bag
from tests.stages._oracle import oracle_encoders


@pytest.fixture(scope="module")
def oracle(sample_bag, cpu):
    bag = read_bag(sample_bag)
    return bag, oracle_encoders(bag, cpu)


def _iou(pred, truth):
    union = np.logical_or(pred, truth).sum()
    return np.logical_and(pred, truth).sum() / union


def _run(sample_bag, preset, encoders, prompts):
    pipeline = Otas2D(preset, encoders, prompts)
    results = []
    for batch in same_size_batches(FrameReader(sample_bag), 4):
        out = pipeline.run([f.rgb for f in batch])
        results += [(f.stamp_ns, seg) for f, seg in zip(batch, out.segmentations, strict=True)]
    return results


def test_oracles_fit_the_encoder_protocols(oracle):
    _, encoders = oracle
    assert isinstance(encoders.vision, VisionEncoder)
    assert isinstance(encoders.language, DenseLanguageEncoder)
    assert isinstance(encoders.text, TextEncoder)


def test_road_iou_is_at_least_0_9_without_refinement(sample_bag, oracle):
    bag, encoders = oracle
    preset = load_preset("small", refine=False)
    prompts = PromptSet.single(("road",), ("sky", "grass", "tree", "rock", "water"))
    results = _run(sample_bag, preset, encoders, prompts)
    assert len(results) == 12
    pred = np.stack([seg.labels == 1 for _, seg in results])
    truth = np.stack([bag.semantic[stamp] == ROAD for stamp, _ in results])
    assert pred.shape == truth.shape == (12, 120, 160)
    iou = _iou(pred, truth)
    print(f"road IoU {iou:.4f}")
    assert iou >= 0.9, iou
    # orientation: the road is at the bottom of the image, and so is the prediction
    assert pred[:, -10:].mean() > 0.5 > pred[:, :10].mean()


def test_multi_class_labels_follow_the_ground_truth(sample_bag, oracle):
    bag, encoders = oracle
    preset = dataclasses.replace(load_preset("large", refine=False), alignment=load_preset("small").alignment)
    road = PromptClass("road", ("road",), ("sky", "grass"), 0.5, (255, 0, 0))
    tree = PromptClass("tree", ("tree",), ("sky", "grass"), 0.5, (0, 255, 0))
    prompts = PromptSet((road, tree), multi_class=True)
    results = _run(sample_bag, preset, encoders, prompts)
    labels = np.stack([seg.labels for _, seg in results])
    truth = np.stack([bag.semantic[stamp] for stamp, _ in results])
    assert _iou(labels == 1, truth == ROAD) >= 0.85
    assert _iou(labels == 2, truth == TREE) >= 0.5  # trees are thin and far: coarser at d = 16
    assert ((labels == 0) & np.isin(truth, (ROAD, TREE))).mean() < 0.05


def test_batched_results_equal_frame_by_frame_results(sample_bag, oracle):
    _, encoders = oracle
    preset = load_preset("small", refine=False)
    prompts = PromptSet.single(("road",), ("sky", "grass"))
    frames = list(FrameReader(sample_bag))[:3]
    batched = Otas2D(preset, encoders, prompts).run([f.rgb for f in frames])
    for i, frame in enumerate(frames):
        single = Otas2D(preset, encoders, prompts).run([frame.rgb])
        np.testing.assert_array_equal(single.alignments[0].labels, batched.alignments[i].labels)
        np.testing.assert_array_equal(single.segmentations[0].labels, batched.segmentations[i].labels)


class _Recording:
    """An oracle encoder that records the dtype and range of what it is given."""

    def __init__(self, inner, accepts_uint8: bool) -> None:
        self.inner, self.seen = inner, []
        if accepts_uint8:
            self.accepts_uint8 = True
        self.model_id, self.grid_size = inner.model_id, inner.grid_size
        self.feature_dim = getattr(inner, "feature_dim", None)
        self.embed_dim = getattr(inner, "embed_dim", None)

    def encode(self, images):
        self.seen.append((images.dtype, float(images.max())))
        return self.inner.encode(images)

    def encode_dense(self, images):
        self.seen.append((images.dtype, float(images.max())))
        return self.inner.encode_dense(images)


@pytest.mark.parametrize("accepts_uint8", [False, True])
def test_encoders_get_float_frames_unless_they_accept_uint8(sample_bag, cpu, accepts_uint8):
    import torch

    bag = read_bag(sample_bag)
    encoders = oracle_encoders(bag, cpu)
    vision = _Recording(encoders.vision, accepts_uint8)
    language = _Recording(encoders.language, accepts_uint8)
    encoders = dataclasses.replace(encoders, vision=vision, language=language)
    frames = np.stack([bag.rgb[s] for s in sorted(bag.rgb)][:2])
    Otas2D(load_preset("small", refine=False), encoders, None).run(frames)
    expected = (torch.uint8, float(frames.max())) if accepts_uint8 else (torch.float32, frames.max() / 255.0)
    for dtype, top in vision.seen + language.seen:
        assert dtype == expected[0] and top == pytest.approx(expected[1])
    assert len(vision.seen) == len(language.seen) == 1
