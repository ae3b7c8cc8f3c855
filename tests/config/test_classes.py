"""`--classes FILE`: the documented format, strictly."""

from __future__ import annotations

import pytest

from otas_logs.config.classes import load_classes
from otas_logs.config.preset import PromptConfig
from otas_logs.errors import InputNotFoundError, PipelineConfigError
from otas_logs.stages.prompting import PALETTE, PromptSet

DOC_EXAMPLE = """
negatives = ["sky", "object"]      # optional, shared by all classes
[[class]]
name = "road"
prompts = ["road", "gravel"]
negatives = ["grass"]              # optional, added to the shared ones
threshold = 0.5                    # optional, else the preset's
color = [128, 128, 128]            # optional, else a fixed palette
[[class]]
name = "tree"
prompts = ["tree"]
"""


def test_the_documented_example_loads(tmp_path):
    path = tmp_path / "classes.toml"
    path.write_text(DOC_EXAMPLE)
    classes = load_classes(path)
    assert classes.negatives == ("sky", "object")
    assert [c.name for c in classes.classes] == ["road", "tree"]
    ps = PromptSet.from_config(PromptConfig(threshold=0.7), classes_file=classes)
    assert ps.classes[0].negatives == ("sky", "object", "grass") and ps.classes[1].negatives == (
        "sky",
        "object",
    )
    assert ps.thresholds == (0.5, 0.7)
    assert ps.classes[0].color == (128, 128, 128) and ps.classes[1].color == PALETTE[1]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[class]]\nname = "a"\nprompt = ["a"]\n', r"unknown key 'class\[0\]\.prompt'"),
        ('[[class]]\nname = "a"\n', r"missing key 'class\[0\]\.prompts'"),
        ('negatives = "sky"\n[[class]]\nname = "a"\nprompts = ["a"]\n', "negatives must be a list"),
        ('negative = ["sky"]\n', "unknown key 'negative'"),
        ("", "needs at least one"),
        ('[[class]]\nname = "a"\nprompts = ["a"]\ncolor = [300, 0, 0]\n', "color must be three integers"),
        (
            '[[class]]\nname = "a"\nprompts = ["a"]\n[[class]]\nname = "a"\nprompts = ["b"]\n',
            "duplicate names",
        ),
        ('[[class]]\nname = "a"\nprompts = []\n', "at least one prompt"),
        ("[[class]\n", "not valid TOML"),
    ],
)
def test_bad_classes_files_name_the_file_and_the_problem(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(PipelineConfigError, match=message) as info:
        load_classes(path)
    assert str(path) in str(info.value)


def test_a_missing_classes_file(tmp_path):
    with pytest.raises(InputNotFoundError, match="classes file not found"):
        load_classes(tmp_path / "none.toml")


def test_classes_nested_too_deep_are_one_config_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text('[[class]]\nname = "a"\nprompts = ' + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(PipelineConfigError, match=r"deep\.toml: nested more than 32 levels deep$"):
        load_classes(path)


def test_too_many_classes_are_refused_before_they_are_read_one_by_one(tmp_path):
    # 10**6 classes were parsed for 203 s before the class limit was met
    table = '[[class]]\nname = "c{0}"\nprompts = ["c{0}"]\n'
    path = tmp_path / "many.toml"
    path.write_text("".join(table.format(i) for i in range(300)))
    with pytest.raises(PipelineConfigError, match=r"many\.toml: class has 300 classes; .* at most 254"):
        load_classes(path)
    huge = tmp_path / "huge.toml"
    huge.write_text("".join(table.format(i) for i in range(40_000)))
    with pytest.raises(PipelineConfigError, match=r"huge\.toml: classes file of \d+ bytes; at most 1048576"):
        load_classes(huge)
