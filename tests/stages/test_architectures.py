"""The real architectures with random weights, on 640x480 and 1280x720 frames, for every preset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from otas_logs.bench.model_bench import BENCH_PROMPTS, synthetic_frames
from otas_logs.config import load_preset, preset_names
from otas_logs.stages.pipeline import Otas2D

SIZES = ((640, 480), (1280, 720))
CLIP_GRIDS = {(640, 480): (14, 18), (1280, 720): (14, 24), (1024, 1024): (64, 64)}  # the reference's


@pytest.fixture(scope="module")
def frames():
    return {size: synthetic_frames(1, *size, seed=7) for size in CLIP_GRIDS}


@pytest.mark.slow
@pytest.mark.parametrize("name", preset_names())
def test_every_preset_runs_at_both_sizes_with_the_right_shapes(name, frames, random_encoders, cpu, request):
    from otas_logs.models.clip import ClipEncoder

    preset = load_preset(name)
    refiner = None
    if preset.refine.refiner != "none":
        fixture = {"sam2.1_hiera_t": "sam_tiny", "sam2.1_hiera_l": "sam_large"}[preset.refine.refiner]
        refiner = request.getfixturevalue(fixture)
    e = preset.encoders
    clip = random_encoders.language
    if e.language_short_side_px != clip.short_side_px:  # rellis: the same model at 1024 px
        clip = ClipEncoder(
            clip.model,
            cpu,
            short_side_px=e.language_short_side_px,
            normalization=e.clip_normalization,
            model_id="x",
        )
    encoders = dataclasses.replace(random_encoders, language=clip, text=clip, refiner=refiner)
    d, k = preset.alignment.grid_size, preset.alignment.clusters
    sizes = ((1024, 1024),) if name == "rellis" else SIZES  # the RELLIS protocol's input
    for i, (width, height) in enumerate(sizes):
        # SAM 2.1 sees every frame at its own 1024 px: refined at the first size only (SAM-L on a
        # CPU made this test the suite's slowest), the encoders at both
        refined = refiner is not None and i == 0
        run_with = encoders if refined else dataclasses.replace(encoders, refiner=None)
        result = Otas2D(preset, run_with, BENCH_PROMPTS).run(frames[(width, height)], keep_features=True)
        assert result.encoded.dino_tokens.shape == (1, 16, 16, 384)
        assert result.encoded.clip_dense.shape == (1, *CLIP_GRIDS[(width, height)], 512)
        alignment, seg = result.alignments[0], result.segmentations[0]
        assert alignment.labels.shape == (d, d) and alignment.labels.dtype == np.uint8
        assert int(alignment.labels.max()) < k
        assert alignment.pooled.shape == (k, 512)
        assert seg.similarity.shape == (1, d, d) and seg.labels.shape == (height, width)
        assert seg.refined == refined
        assert np.isfinite(seg.similarity).all()
