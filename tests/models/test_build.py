"""What build_refiner hands SAM 2.1: its own precision (refine.precision), not the encoders'."""

from __future__ import annotations

import pytest
import torch

from otas_logs.config.preset import load_preset
from otas_logs.models import build
from otas_logs.models.runtime import Runtime


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [((), None), (("refine.precision=runtime",), torch.bfloat16), (("refine.precision=fp32",), None)],
)
def test_the_refiner_runs_in_fp32_unless_told_to_follow_the_runtime(
    monkeypatch, random_weights, overrides, expected
):
    """The reference's SAM2ImagePredictor runs in fp32 outside any autocast: every paper preset's
    refiner does too, whatever runtime.precision gives the encoders (bf16 here)."""
    from otas_logs.models import sam2_refiner

    handed: list[Runtime] = []
    monkeypatch.setattr(
        sam2_refiner, "build_sam2_refiner", lambda spec, source, runtime: handed.append(runtime)
    )
    preset = load_preset("small", ("runtime.precision=bf16", *overrides))
    bf16 = Runtime(torch.device("cpu"), "bf16")
    build.build_refiner(preset, random_weights, bf16)
    assert handed[0].device == bf16.device and handed[0].autocast_dtype == expected


def test_sam_embeds_without_autocast_when_its_precision_is_fp32(sam_tiny, monkeypatch):
    """Inside the fp32 refiner nothing is autocast, even when the caller's code is."""
    from otas_logs.models import sam2_refiner

    seen: list[bool] = []
    real = sam2_refiner.image_features

    def spy(model, x):
        seen.append(torch.is_autocast_enabled("cpu"))
        return real(model, x)

    monkeypatch.setattr(sam2_refiner, "image_features", spy)
    refiner = sam2_refiner.Sam2Refiner(sam_tiny.model, Runtime(torch.device("cpu"), "fp32"), model_id="t")
    refiner.embed(torch.rand(1, 3, 32, 32))
    bf16 = sam2_refiner.Sam2Refiner(sam_tiny.model, Runtime(torch.device("cpu"), "bf16"), model_id="t")
    bf16.embed(torch.rand(1, 3, 32, 32))
    assert seen == [False, True]


def test_provenance_names_the_refiners_own_precision(sam_tiny):
    """EncoderSet.provenance()["refiner_precision"]: the refiner's, none without one."""
    assert build._refiner_precision(sam_tiny) == "fp32"
    assert build._refiner_precision(None) is None
