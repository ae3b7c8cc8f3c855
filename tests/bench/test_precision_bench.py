"""bench precision: bf16 against fp32 masks, on the oracle encoders and on the real architectures."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from otas_logs.bench.precision_bench import compare_precisions
from otas_logs.cli import main
from otas_logs.config import load_preset
from otas_logs.stages.prompting import PromptSet
from tests._bagdata import read_bag
from tests.stages._oracle import oracle_encoders

# Relative token errors of bf16 autocast measured on the real architectures (random weights, the
# sample log, this suite's 2-core CPU): DINO 3.4e-3, CLIP 1.0e-2.
BF16_TOKEN_ERROR = {"dino": 3.4e-3, "clip": 1.0e-2}


class _Bf16Like:
    """An oracle encoder whose tokens carry bf16 errors: rounded to bf16, plus seeded noise of the
    relative size bf16 autocast gives the real encoder."""

    def __init__(self, inner, error: float, seed: int) -> None:
        self.inner, self.error, self.seed = inner, error, seed
        self.model_id = inner.model_id
        self.grid_size = inner.grid_size

    def _perturbed(self, tokens: torch.Tensor) -> torch.Tensor:
        noise = torch.randn(tokens.shape, generator=torch.Generator().manual_seed(self.seed))
        scale = self.error * tokens.norm() / noise.norm()
        return (tokens + noise * scale).to(torch.bfloat16).float()

    def encode(self, images):
        return self._perturbed(self.inner.encode(images))

    def encode_dense(self, images):
        return self._perturbed(self.inner.encode_dense(images))

    def encode_text(self, prompts):
        return self.inner.encode_text(prompts)


def _prompts() -> PromptSet:
    return PromptSet.single(("road",), ("tree", "grass", "sky"))


@pytest.fixture(scope="module")
def oracle_case(sample_bag):
    bag = read_bag(sample_bag)
    return bag, [bag.rgb[s] for s in sorted(bag.rgb)]


def test_the_same_precision_twice_agrees_everywhere(oracle_case, cpu) -> None:
    bag, images = oracle_case
    result = compare_precisions(
        load_preset("small", refine=False), lambda _: oracle_encoders(bag, cpu), images, _prompts()
    )
    assert result.frames == 12 and (result.width, result.height) == (images[0].shape[1], images[0].shape[0])
    assert result.pixel_agreement == 1.0 and result.worst_frame_agreement == 1.0
    assert result.token_error == {"dino": 0.0, "clip": 0.0}
    assert 0.05 < result.fp32_coverage < 0.95  # the road: the agreement is about real masks
    assert result.bf16_could_be_default


def test_oracle_tokens_with_bf16_errors_move_few_mask_pixels(oracle_case, cpu) -> None:
    bag, images = oracle_case

    def build(precision):
        encoders = oracle_encoders(bag, cpu)
        if precision == "fp32":
            return encoders
        vision = _Bf16Like(encoders.vision, BF16_TOKEN_ERROR["dino"], seed=1)
        language = _Bf16Like(encoders.language, BF16_TOKEN_ERROR["clip"], seed=2)
        return dataclasses.replace(encoders, vision=vision, language=language, text=encoders.text)

    result = compare_precisions(load_preset("small", refine=False), build, images, _prompts())
    worst = result.worst_frame_agreement
    print(f"oracle, bf16-sized token errors: {result.pixel_agreement:.4%}, worst {worst:.4%}")
    for name, expected in BF16_TOKEN_ERROR.items():
        assert result.token_error[name] == pytest.approx(expected, rel=0.25)
    assert 0.9 < result.pixel_agreement < 1.0  # moved, but few: features the classes separate well


def test_frames_of_several_sizes_are_refused(oracle_case, cpu) -> None:
    from otas_logs.errors import UsageError

    bag, images = oracle_case
    with pytest.raises(UsageError, match="several sizes"):
        compare_precisions(
            load_preset("small", refine=False),
            lambda _: oracle_encoders(bag, cpu),
            [images[0], images[1][:-2]],
            _prompts(),
        )


def test_bench_precision_runs_both_precisions_of_the_real_architectures(sample_bag, capsys) -> None:
    code = main(
        [
            "bench",
            "precision",
            str(sample_bag),
            "--no-refine",
            "--weights",
            "random",
            "--device",
            "cpu",
            "--max-frames",
            "2",
            "--set",
            "runtime.batch_size=2",
            "--json",
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    row = json.loads(captured.out)
    assert row["frames"] == 2 and row["refiner"] == "none" and row["weights"] == "random"
    assert 0.0 < row["pixel_agreement"] <= 1.0
    assert 0.0 < row["token_error"]["dino"] < 0.1 and 0.0 < row["token_error"]["clip"] < 0.1  # bf16 ran
    assert row["fp32_s_per_frame"] > 0 and row["bf16_s_per_frame"] > 0
    assert "random weights" in captured.err
    assert (
        "models: small on cpu, fp32" in captured.err and "models: small on cpu, bf16-autocast" in captured.err
    )
    assert np.isclose(row["speedup"], row["fp32_s_per_frame"] / row["bf16_s_per_frame"])
