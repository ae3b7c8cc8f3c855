"""The real architectures with random weights, on 640x480 and 1280x720 frames, for every preset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from otas_logs.bench.model_bench import BENCH_PROMPTS, synthetic_frames
from otas_logs.config import load_preset, preset_names
from otas_logs.stages.pipeline import Otas2D

SIZES = ((640, 480), (1280, 720))


@pytest.fixture(scope="module")
def frames():
    return {size: synthetic_frames(1, *size, seed=7) for size in SIZES}


@pytest.mark.slow
@pytest.mark.parametrize("name", preset_names())
def test_every_preset_runs_at_both_sizes_with_the_right_shapes(name, frames, random_encoders, request):
    preset = load_preset(name)
    refiner = None
    if preset.refine.refiner != "none":
        fixture = {"sam2.1_hiera_t": "sam_tiny", "sam2.1_hiera_l": "sam_large"}[preset.refine.refiner]
        refiner = request.getfixturevalue(fixture)
    encoders = dataclasses.replace(random_encoders, refiner=refiner)
    d, k = preset.alignment.grid_size, preset.alignment.clusters
    for width, height in SIZES:
        result = Otas2D(preset, encoders, BENCH_PROMPTS).run(frames[(width, height)], keep_features=True)
        assert result.encoded.dino_tokens.shape == (1, 16, 16, 384)
        assert result.encoded.clip_dense.shape == (1, 14, 19 if width == 640 else 25, 512)
        alignment, seg = result.alignments[0], result.segmentations[0]
        assert alignment.labels.shape == (d, d) and alignment.labels.dtype == np.uint8
        assert int(alignment.labels.max()) < k
        assert alignment.pooled.shape == (k, 512)
        assert seg.similarity.shape == (1, d, d) and seg.labels.shape == (height, width)
        assert seg.refined == (refiner is not None)
        assert np.isfinite(seg.similarity).all()
