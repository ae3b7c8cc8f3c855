"""`otas-logs features`: one image in, every intermediate array out, marked when weights are random."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from otas_logs.cli import main
from otas_logs.cli.flags import as_flags
from otas_logs.models.weights import RANDOM_WEIGHTS_WARNING
from otas_logs.sample import SampleOptions
from otas_logs.sample.bag import SampleRig


@pytest.fixture(scope="module")
def image(tmp_path_factory):
    rig = SampleRig.build(SampleOptions(frames=2, width=200, height=150, seed=3))
    path = tmp_path_factory.mktemp("img") / "frame.png"
    cv2.imwrite(str(path), rig.render(rig.color_stamp_ns(1), with_color=True).rgb[:, :, ::-1])
    return path


def test_features_saves_the_intermediate_arrays(image, tmp_path, capsys):
    out = tmp_path / "f.npz"
    args = ["features", str(image), "-o", str(out), "--weights", "random", "--device", "cpu", "--no-refine"]
    assert main([*args, "--prompt", "road", "--prompt", "gravel", "--negative", "sky"]) == 0
    captured = capsys.readouterr()
    assert as_flags(RANDOM_WEIGHTS_WARNING) in captured.err  # the CLI's words: --weights random
    with np.load(out) as data:
        assert data["dino_tokens"].shape == (16, 16, 384)
        assert data["clip_dense"].shape == (14, 18, 512)  # 150 x 200 -> 224 x 298 px, 18 whole patches
        assert data["labels"].shape == (16, 16) and data["labels"].dtype == np.uint8
        assert data["pooled"].shape == (24, 512)
        assert data["text"].shape == (3, 512)
        assert list(data["prompts"]) == ["road", "gravel", "sky"]
        assert data["similarity"].shape == (16, 16)
        assert 0.0 <= data["similarity"].min() and data["similarity"].max() <= 1.0
        assert data["mask"].shape == (150, 200)
        assert bool(data["random_weights"])
        provenance = json.loads(str(data["provenance"]))
    assert provenance["random_weights"] is True and provenance["weights"] == "random"
    assert provenance["preset"] == "small" and provenance["refiner_model"] == "none"
    assert provenance["vision_model"] == "timm/vit_small_patch14_reg4_dinov2.lvd142m"
    assert provenance["prompts"]["classes"][0]["negative"] == ["sky"]
    assert main(args) == 2  # exists: refused without --overwrite
    assert "--overwrite" in capsys.readouterr().err


def test_features_with_refinement_imagenet_statistics_and_no_prompts(image, tmp_path, capsys):
    out = tmp_path / "g.npz"
    args = ["features", str(image), "-o", str(out), "--weights", "random", "--device", "cpu"]
    assert main([*args, "--clip-normalization", "clip", "--set", "alignment.clusters=6"]) == 0
    assert "no prompts" in capsys.readouterr().err
    with np.load(out) as data:
        assert "similarity" not in data and data["text"].shape == (0, 512)
        assert data["pooled"].shape == (6, 512)
        provenance = json.loads(str(data["provenance"]))
    assert provenance["preset_config"]["encoders"]["clip_normalization"] == "clip"
    assert provenance["refiner_model"] == "sam2/facebook/sam2.1-hiera-tiny"


def test_features_errors_are_one_line(image, tmp_path, capsys):
    base = ["features", "-o", str(tmp_path / "x.npz"), "--weights", "random", "--device", "cpu"]
    assert main([*base[:1], str(tmp_path / "missing.png"), *base[1:]]) == 2
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    assert main([*base[:1], str(bad), *base[1:]]) == 1
    assert main([*base[:1], str(image), *base[1:], "--set", "alignment.clusters=x"]) == 2
    assert main([*base[:1], str(image), *base[1:], "--negative", "sky", "--no-refine"]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 4
    assert "missing.png" in errors[0] and "bad.png" in errors[1] and "--set alignment.clusters=x" in errors[2]
    assert not (tmp_path / "x.npz").exists()


def test_hub_weights_offline_fail_at_once_with_both_remedies(image, tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf")}
    code = "import sys; from otas_logs.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["features", str(image), "-o", str(tmp_path / "h.npz"), "--device", "cpu"]
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, check=False
    )
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: dinov2_vits14_reg4: weights not available: hub id")
    assert "weights fetch" in last and "--weights random" in last
