"""Prompt scores, normalisation modes, thresholds and multi-class labelling."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from otas_logs.config.preset import ClassSpec, PromptConfig
from otas_logs.errors import PipelineConfigError
from otas_logs.stages.prompting import (
    BACKGROUND_LABEL,
    PALETTE,
    PromptClass,
    PromptSet,
    assign_classes,
    cell_scores,
    cluster_scores,
    normalise_scores,
    topic_safe,
)
from otas_logs.stages.refine import upsample_scores


class TableText:
    """A text encoder double: fixed vectors per prompt, and a log of what it was asked."""

    embed_dim = 3

    def __init__(self, table):
        self.table = {k: F.normalize(torch.tensor(v, dtype=torch.float32), dim=0) for k, v in table.items()}
        self.calls = []

    def encode_text(self, prompts):
        self.calls.append(list(prompts))
        return torch.stack([self.table[p] for p in prompts]) if prompts else torch.zeros(0, 3)


TEXT = TableText({"road": [1, 0, 0], "gravel": [0.8, 0.6, 0], "sky": [0, 1, 0], "grass": [0, 0, 1]})


def test_score_is_mean_positive_minus_mean_negative_cosine():
    prompts = PromptSet.single(("road", "gravel"), ("sky", "grass"))
    pooled = F.normalize(torch.tensor([[[1.0, 0, 0], [0, 1, 0], [1, 1, 1]]]), dim=-1)  # (1, k=3, 3)
    scores = cluster_scores(pooled, prompts, TEXT)
    assert scores.shape == (1, 1, 3)
    t = TEXT.table
    for j in range(3):
        v = pooled[0, j]
        expected = (v @ t["road"] + v @ t["gravel"]) / 2 - (v @ t["sky"] + v @ t["grass"]) / 2
        assert scores[0, 0, j] == pytest.approx(float(expected), abs=1e-6)
    assert TEXT.calls[-1] == ["road", "gravel", "sky", "grass"]  # each prompt asked once per call


def test_no_negatives_means_the_plain_positive_mean():
    prompts = PromptSet.single(("road",))
    pooled = torch.tensor([[[1.0, 0, 0], [0, 1, 0]]])
    assert torch.allclose(cluster_scores(pooled, prompts, TEXT), torch.tensor([[[1.0, 0.0]]]))


def test_cell_scores_give_every_cell_its_clusters_score():
    scores = torch.tensor([[[0.1, 0.7, -0.2]]])  # (B=1, C=1, k=3)
    labels = torch.tensor([[[2, 1], [0, 2]]])
    assert torch.allclose(cell_scores(scores, labels), torch.tensor([[[[-0.2, 0.7], [0.1, -0.2]]]]))


def test_minmax_normalisation_and_its_range_floor():
    s = torch.tensor([[[[0.2, 0.4], [0.3, 0.2]]]])
    out = normalise_scores(s, "minmax", 0.05)
    assert torch.allclose(out, torch.tensor([[[[0.0, 1.0], [0.5, 0.0]]]]))
    flat = torch.tensor([[[[0.30, 0.31], [0.30, 0.30]]]])  # range 0.01 < floor: nothing reaches 0.5
    assert float(normalise_scores(flat, "minmax", 0.05).max()) == pytest.approx(0.2, abs=1e-6)
    # the reference's denominator: max(max - min, 0.05) + 1e-8
    exact = torch.tensor([[[[0.0, 0.05]]]], dtype=torch.float64)
    assert float(normalise_scores(exact, "minmax", 0.05).max()) == 0.05 / (0.05 + 1e-8)
    assert torch.equal(normalise_scores(s, "absolute"), s)
    with pytest.raises(ValueError):
        normalise_scores(s, "zscore")


def test_minmax_puts_something_above_threshold_even_when_the_class_is_absent_absolute_does_not():
    absent = torch.tensor([[[[-0.30, -0.20], [-0.25, -0.28]]]])  # the class scores negative everywhere
    assert bool((normalise_scores(absent, "minmax") > 0.5).any())
    assert not bool((normalise_scores(absent, "absolute") > 0.0).any())


def test_multi_class_argmax_with_background_when_no_class_passes():
    normalised = torch.tensor([[[[0.9, 0.2, 0.6]], [[0.7, 0.3, 0.8]]]])  # (B=1, C=2, 1, 3)
    labels = assign_classes(normalised, (0.5, 0.75))
    # cell 0: only class 0 passes -> 1; cell 1: none -> 0; cell 2: both pass, 0.8 > 0.6 -> 2
    assert labels.tolist() == [[[1, BACKGROUND_LABEL, 2]]]
    assert labels.dtype == torch.uint8


def test_prompt_set_from_config_cli_replaces_preset_and_templates_apply():
    config = PromptConfig(positive=("road",), negative=("sky",), template="a photo of {}", threshold=0.6)
    ps = PromptSet.from_config(config)
    assert ps.classes[0].positives == ("a photo of road",) and ps.classes[0].negatives == ("a photo of sky",)
    assert ps.class_names == ("road",) and not ps.multi_class  # named by the prompt, not the template
    ps = PromptSet.from_config(config, positive=("gravel road", "dirt"))
    assert ps.classes[0].positives == ("a photo of gravel road", "a photo of dirt") and ps.thresholds == (
        0.6,
    )
    assert PromptSet.from_config(PromptConfig()) is None
    absolute = PromptSet.from_config(PromptConfig(positive=("road",), normalization="absolute"))
    assert absolute.thresholds == (0.0,)  # S > 0: nearer the positives; 0.5 would never pass


def test_a_lone_empty_negative_means_no_negatives_as_in_the_reference():
    """``--negative ""`` replaces the preset's negatives with none (the reference's default
    ``neg_prompts=[""]`` skips them); the empty string is never encoded as a prompt."""
    config = PromptConfig(positive=("road",), negative=("sky",), template="a photo of {}")
    single = PromptSet.from_config(config, negative=("",))
    assert single.classes[0].negatives == () and "a photo of " not in single.texts()
    assert PromptSet.from_config(PromptConfig(positive=("road",), negative=("",))).classes[0].negatives == ()
    classes = PromptConfig(negative=("sky",), classes=(ClassSpec("road", ("road",), negatives=("",)),))
    assert PromptSet.from_config(classes, negative=("",)).classes[0].negatives == ()
    assert PromptSet.from_config(classes).classes[0].negatives == ("sky",)
    scores = cluster_scores(
        torch.tensor([[[1.0, 0.0, 0.0]]]), single, TableText({"a photo of road": [1, 0, 0]})
    )
    assert torch.allclose(scores, torch.ones(1, 1, 1))  # the positive mean alone
    with_sky = PromptSet.from_config(config, negative=("", "sky"))  # not alone: an ordinary prompt
    assert with_sky.classes[0].negatives == ("a photo of ", "a photo of sky")


def test_prompt_set_from_classes_with_shared_and_own_negatives_thresholds_and_colours():
    config = PromptConfig(
        negative=("thing",),
        classes=(
            ClassSpec("Road", ("road", "gravel"), negatives=("grass",)),
            ClassSpec("tall tree", ("tree",), threshold=0.8, color=(1, 2, 3)),
        ),
        threshold=0.5,
    )
    ps = PromptSet.from_config(config)
    assert ps.multi_class and ps.class_names == ("road", "tall_tree")
    assert ps.thresholds == (0.5, 0.8)
    assert ps.classes[0].negatives == ("thing", "grass") and ps.classes[1].negatives == ("thing",)
    assert ps.classes[0].color == PALETTE[0] and ps.classes[1].color == (1, 2, 3)
    assert ps.texts() == ["road", "gravel", "tree", "thing", "grass"]


def test_per_class_negatives_enter_that_class_score_only():
    road = PromptClass("road", ("road",), ("sky", "grass"), 0.5, (0, 0, 0))
    other = PromptClass("gravel", ("gravel",), ("sky",), 0.5, (0, 0, 0))
    pooled = F.normalize(torch.tensor([[[1.0, 1.0, 0.0]]]), dim=-1)
    scores = cluster_scores(pooled, PromptSet((road, other), multi_class=True), TEXT)
    v, t = pooled[0, 0], TEXT.table
    assert scores[0, 0, 0] == pytest.approx(
        float(v @ t["road"] - (v @ t["sky"] + v @ t["grass"]) / 2), abs=1e-6
    )
    assert scores[0, 1, 0] == pytest.approx(float(v @ t["gravel"] - v @ t["sky"]), abs=1e-6)


def test_topic_safe_names():
    assert topic_safe("Gravel Road!") == "gravel_road"
    assert topic_safe("3d thing") == "c_3d_thing"
    assert topic_safe("  ") == "class"


def test_image_labels_are_upsampled_with_cell_centres_on_pixel_centres():
    grid = torch.zeros(1, 1, 4, 4)
    grid[..., 2:, :] = 1.0  # bottom half of the cells
    labels = assign_classes(upsample_scores(grid, 8, 12), (0.5,))
    assert labels.shape == (1, 8, 12)
    assert labels[0, :4].eq(0).all() and labels[0, 4:].eq(1).all()  # symmetric split, no half-cell shift


def test_prompt_count_per_run_is_limited_with_a_clear_error(tmp_path):
    """Before: any number was accepted; 3000 prompts took minutes of text encoding."""
    from otas_logs.config.classes import load_classes
    from otas_logs.config.preset import MAX_PROMPTS

    assert len(PromptSet.single([f"p{i}" for i in range(MAX_PROMPTS - 1)], ["sky"]).texts()) == MAX_PROMPTS
    with pytest.raises(
        PipelineConfigError, match=f"{MAX_PROMPTS + 1} distinct prompts .* at most {MAX_PROMPTS}"
    ):
        PromptSet.single([f"p{i}" for i in range(MAX_PROMPTS)], ["sky"])
    config = PromptConfig(template="a photo of {}")
    with pytest.raises(PipelineConfigError, match=f"at most {MAX_PROMPTS} per run"):
        PromptSet.from_config(config, positive=[f"p{i}" for i in range(MAX_PROMPTS + 1)])
    path = tmp_path / "many.toml"
    names = ", ".join(f'"p{i}"' for i in range(MAX_PROMPTS + 1))
    path.write_text(f'[[class]]\nname = "road"\nprompts = [{names}]\n')
    with pytest.raises(
        PipelineConfigError, match=rf"many\.toml: class has {MAX_PROMPTS + 1} distinct prompts"
    ):
        load_classes(path)


def test_a_non_finite_threshold_is_refused_however_it_is_set():
    """Before: query --threshold nan (a replaced class threshold) labelled nothing, silently."""
    import dataclasses
    import math

    prompts = PromptSet.single(["road"], ["sky"])
    for value in (math.nan, math.inf):
        classes = tuple(dataclasses.replace(c, threshold=value) for c in prompts.classes)
        with pytest.raises(PipelineConfigError, match=f"class 'road': threshold {value} must be a finite"):
            dataclasses.replace(prompts, classes=classes)
