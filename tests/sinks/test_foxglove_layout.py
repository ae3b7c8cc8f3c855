"""`annotate --foxglove-layout`: a Foxglove layout whose panels show the run's own topics."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from otas_logs.cli import main
from otas_logs.sample import topics as T
from otas_logs.sample.trajectory import OPTICAL_FRAME
from otas_logs.sinks.foxglove_layout import mosaic_leaves
from tests.jobs._mcap import CAMERA, RANDOM


def _channels(path):
    with open(path, "rb") as stream:
        return {c.topic for c in make_reader(stream).get_summary().channels.values()}


def _named_topics(layout):
    names = set()
    for config in layout["configById"].values():
        mode = config.get("imageMode", {})
        names |= {t for t in (mode.get("imageTopic"), mode.get("calibrationTopic")) if t}
        names |= set(config.get("topics", {}))
    return names


@pytest.fixture(scope="module")
def layout_run(sample_bag, tmp_path_factory):
    folder = tmp_path_factory.mktemp("foxglove")
    out, layout = folder / "run.otas.mcap", folder / "run.layout.json"
    classes = folder / "classes.toml"
    classes.write_text(
        'negatives = ["sky"]\n[[class]]\nname = "Gravel Road"\nprompts = ["gravel road"]\n'
        '[[class]]\nname = "dirt"\nprompts = ["dirt"]\n'
    )
    args = ["annotate", str(sample_bag), "-o", str(out), "--foxglove-layout", str(layout), *RANDOM]
    assert main([*args, "--classes", str(classes), "--max-frames", "3"]) == 0
    return out, layout


def test_the_layout_is_foxglove_json_naming_only_the_runs_topics(layout_run):
    out, path = layout_run
    layout = json.loads(path.read_text())
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(layout)
    assert all(k.split("!")[0] in {"Image", "3D"} and "!" in k for k in layout["configById"])
    leaves = mosaic_leaves(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"]) and len(set(leaves)) == len(leaves)
    named = _named_topics(layout)
    assert named <= _channels(out)
    images = {c["imageMode"]["imageTopic"] for k, c in layout["configById"].items() if k.startswith("Image!")}
    assert {"/otas/overlay/compressed", "/otas/gravel_road/mask", CAMERA} <= images
    assert {T.DEPTH_TOPIC, "/otas/dirt/mask"} <= images
    (three_d,) = (c for k, c in layout["configById"].items() if k.startswith("3D!"))
    assert three_d["followTf"] == OPTICAL_FRAME and three_d["followMode"] == "follow-pose"
    assert not list(path.parent.glob(".*partial*"))


def test_an_existing_layout_needs_overwrite_and_may_not_be_another_output(sample_bag, layout_run, capsys):
    out, layout = layout_run
    before = layout.read_text()
    args = ["annotate", str(sample_bag), "-o", str(out.with_name("again.mcap")), *RANDOM, "--prompt", "x"]
    assert main([*args, "--foxglove-layout", str(layout)]) != 0
    assert "output exists" in capsys.readouterr().err and layout.read_text() == before
    assert main([*args, "--foxglove-layout", str(out.with_name("again.mcap"))]) != 0
    assert "must name different files" in capsys.readouterr().err
    assert main([*args, "--foxglove-layout", str(sample_bag)]) != 0
    assert "overwrite the input log" in capsys.readouterr().err
