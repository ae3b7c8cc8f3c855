"""The tune session without a browser: sampling, scoring as prompt does, coverage, saved classes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from otas_logs.config.classes import load_classes
from otas_logs.errors import NotAnnotatedError, OutputExistsError, PipelineConfigError, UsageError
from otas_logs.jobs.reprompt import PromptRequest, reprompt
from otas_logs.models.weights import parse_weights
from otas_logs.sample.scene import SKY, TREE
from otas_logs.stages.prompting import PromptSet
from otas_logs.tune.images import composite_png
from otas_logs.tune.session import TuneSession, load_sample, spread_indices
from otas_logs.tune.state import classes_toml, save_classes, state_from_json
from tests.jobs._mcap import decoded, header_ns

STATE = {
    "negatives": ["grass"],
    "classes": [
        {"name": "tree", "prompts": ["tree"], "threshold": 0.5, "color": [0, 200, 0]},
        {"name": "sky", "prompts": ["sky"], "negatives": ["rock"], "threshold": 0.5},
        {"name": "typing", "prompts": []},  # a class still being typed: left out
    ],
}


def _iou(a, b):
    return np.logical_and(a, b).sum() / np.logical_or(a, b).sum()


def test_the_sample_is_spread_over_the_log(oracle_annotated):
    path, bag, text = oracle_annotated
    assert spread_indices(100, 4) == [0, 33, 66, 99] and spread_indices(3, 32) == [0, 1, 2]
    frames = load_sample(path, text, 4)
    stamps = sorted(bag.rgb)
    assert [f.stamp_ns for f in frames] == [stamps[i] for i in spread_indices(len(stamps), 4)]
    assert all(f.rgb is not None for f in frames)
    assert len(load_sample(path, text)) == 12  # default 32: all of a short log


def test_masks_follow_the_ground_truth_and_coverage_counts_pixels(session, oracle_annotated):
    _, bag, _ = oracle_annotated
    result = session.masks(state_from_json(STATE))
    labels = np.stack(result.labels)
    truth = np.stack([bag.semantic[f.stamp_ns] for f in session.frames])
    assert _iou(labels == 1, truth == TREE) >= 0.5 and _iou(labels == 2, truth == SKY) >= 0.85
    assert result.coverage["tree"] == pytest.approx((labels == 1).mean())
    assert set(result.coverage) == {"tree", "sky"} and result.colors[0] == (0, 200, 0)


def test_text_vectors_are_encoded_once_per_prompt_string(session, oracle_annotated):
    text = oracle_annotated[2]
    text.calls.clear()
    state = state_from_json(STATE)
    session.masks(state)
    session.masks(state)
    assert sorted(t for call in text.calls for t in call) == ["grass", "rock", "sky", "tree"]


def test_masks_equal_what_prompt_writes_with_the_saved_file(session, oracle_annotated, tmp_path):
    path, _, text = oracle_annotated
    state = state_from_json(STATE)
    saved = save_classes(state, session.preset, tmp_path / "chosen.toml", inputs=[path])
    named = load_classes(saved)
    assert [c.name for c in named.classes] == ["tree", "sky"] and named.negatives == ("grass",)
    assert named.classes[1].negatives == ("rock",) and named.classes[0].color == (0, 200, 0)
    prompts = PromptSet.from_config(session.preset.prompts, classes_file=named)
    out = tmp_path / "reprompted.mcap"
    reprompt(PromptRequest(path, out), session.preset, text, prompts, weights=parse_weights("random"))
    ours = {f.stamp_ns: lab for f, lab in zip(session.frames, session.masks(state).labels, strict=True)}
    written = {header_ns(m.header): m for _, _, _, m in decoded(out, ["/otas/labels"])}
    assert set(written) == set(ours)
    for stamp, msg in written.items():
        np.testing.assert_array_equal(
            np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width), ours[stamp]
        )


def test_saving_never_overwrites_an_input_or_an_existing_file(session, oracle_annotated, tmp_path):
    path = oracle_annotated[0]
    state = state_from_json(STATE)
    with pytest.raises(UsageError, match="overwrite the input"):
        save_classes(state, session.preset, path, inputs=[path], overwrite=True)
    (tmp_path / "x.toml").write_text("keep")
    with pytest.raises(OutputExistsError):
        save_classes(state, session.preset, tmp_path / "x.toml", inputs=[path])
    assert (tmp_path / "x.toml").read_text() == "keep"
    with pytest.raises(UsageError, match="nothing to save"):
        classes_toml(state_from_json({"classes": []}), session.preset)


def test_odd_names_round_trip_through_toml(session, tmp_path):
    state = state_from_json({"classes": [{"name": 'a "q" \\ \x7f é', "prompts": ["tree\n"]}]})
    loaded = load_classes(save_classes(state, session.preset, tmp_path / "odd.toml"))
    assert loaded.classes[0].name == 'a "q" \\ \x7f é' and loaded.classes[0].threshold == 0.5


def test_bad_page_input_is_a_config_error():
    for bad in ([], {"classes": [{"prompts": "tree"}]}, {"classes": [{"prompts": ["a"], "threshold": "x"}]}):
        with pytest.raises(PipelineConfigError):
            state_from_json(bad)
    twice = {"classes": [{"name": "a", "prompts": ["x"]}, {"name": "a", "prompts": ["y"]}]}
    with pytest.raises(PipelineConfigError):
        state_from_json(twice)


def test_logs_without_tokens_are_one_line_errors(sample_bag, oracle_annotated, tmp_path):
    text = oracle_annotated[2]
    with pytest.raises(NotAnnotatedError, match="/otas/tokens"):
        load_sample(sample_bag, text)
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap")
    with pytest.raises(NotAnnotatedError.__mro__[1]):  # InputLogError
        load_sample(junk, text)


class _HalfRefiner:
    """Refines every class mask to its left half: easy to tell from the unrefined one."""

    model_id = "test/half"
    prompt_size = 8

    def __init__(self):
        self.embedded = 0

    def embed(self, images):
        self.embedded += 1
        return tuple(images.shape[-2:])  # the "embedding": the size the masks are made at

    def refine(self, embedding, frame, logits):
        masks = torch.nn.functional.interpolate(logits[:, None], size=embedding, mode="nearest")[:, 0] > 0
        masks[..., masks.shape[-1] // 2 :] = False
        return masks


def test_refinement_changes_the_selected_frame_only_and_embeds_it_once(oracle_annotated, session):
    path, _, text = oracle_annotated
    refiner = _HalfRefiner()
    refining = TuneSession(session.frames, session.preset, text, refiner=lambda: refiner, source=path)
    state = state_from_json(STATE)
    plain, refined = refining.masks(state), refining.masks(state, refine=2)
    refining.masks(state, refine=2)
    assert refiner.embedded == 1 and refined.refined == 2
    half = refined.labels[2].shape[1] // 2
    assert (plain.labels[2][:, half:] > 0).any() and not refined.labels[2][:, half:].any()
    pairs = enumerate(zip(plain.labels, refined.labels, strict=True))
    assert all(np.array_equal(a, b) for i, (a, b) in pairs if i != 2)
    without = TuneSession(session.frames, session.preset, text, refine_unavailable="no refiner here")
    with pytest.raises(UsageError, match="refinement is off: no refiner here"):
        without.masks(state, refine=0)


def test_composites_are_transparent_where_no_class_is():
    import cv2

    labels = np.zeros((4, 6), np.uint8)
    labels[1, 2] = 1
    png = cv2.imdecode(np.frombuffer(composite_png(labels, [(255, 0, 0)]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert png.shape == (4, 6, 4) and (png[..., 3] > 0).sum() == 1 and tuple(png[1, 2]) == (0, 0, 255, 255)


def test_the_text_cache_refills_every_string_of_a_call_when_it_overflows(monkeypatch):
    import torch

    from otas_logs.tune import session as tune_session

    calls = []

    class Counting:
        model_id, embed_dim = "counting", 2

        def encode_text(self, prompts):
            calls.append(list(prompts))
            return torch.tensor([[float(len(p)), 1.0] for p in prompts])

    monkeypatch.setattr(tune_session, "_TEXT_CACHE", 2)
    text = tune_session._CachedText(Counting())
    assert text.encode_text(["a", "bb"]).tolist() == [[1.0, 1.0], [2.0, 1.0]]
    # "a" is cached, "ccc" is not and overflows the cache: both come back, "a" encoded again
    assert text.encode_text(["a", "ccc"]).tolist() == [[1.0, 1.0], [3.0, 1.0]]
    assert calls == [["a", "bb"], ["a", "ccc"]]
    assert text.encode_text(["ccc"]).tolist() == [[3.0, 1.0]] and len(calls) == 2


def test_the_page_starts_from_the_classes_in_the_provenance():
    from otas_logs.errors import PipelineConfigError
    from otas_logs.stages.prompting import PromptClass, PromptSet
    from otas_logs.tune.state import state_from_provenance, state_to_json

    road = PromptClass("road", ("road", "gravel"), ("sky", "grass"), 0.42, (200, 10, 10))
    tree = PromptClass("woods", ("tree",), ("sky", "grass", "rock"), 0.6, (10, 150, 10))
    state = state_from_provenance(PromptSet((road, tree), multi_class=True).to_dict())
    assert state_to_json(state) == {
        "negatives": ["sky", "grass"],
        "classes": [
            {
                "name": "road",
                "prompts": ["road", "gravel"],
                "negatives": [],
                "threshold": 0.42,
                "color": [200, 10, 10],
            },
            {
                "name": "woods",
                "prompts": ["tree"],
                "negatives": ["rock"],
                "threshold": 0.6,
                "color": [10, 150, 10],
            },
        ],
    }
    assert state_from_json(state_to_json(state)) == state  # what the page sends back reads the same
    assert state_from_provenance(None).classes == ()  # tokens only: one empty class
    with pytest.raises(PipelineConfigError, match="threshold"):
        state_from_provenance({"classes": [{"name": "a", "positive": ["a"], "threshold": "high"}]})
