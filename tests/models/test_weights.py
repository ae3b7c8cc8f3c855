"""Weights sources, `weights fetch` (downloads from file:// URLs here, never the internet) and `check`."""

from __future__ import annotations

import hashlib
import json

import pytest

from otas_logs.cli import main
from otas_logs.errors import InputNotFoundError, ModelLoadError
from otas_logs.models.catalog import CATALOG, models_for
from otas_logs.models.fetch import check_weights, fetch_weights
from otas_logs.models.weights import RANDOM_WEIGHTS_WARNING, parse_weights


def test_parse_weights(tmp_path):
    assert parse_weights("hub").kind == "hub"
    assert parse_weights("random").is_random
    assert parse_weights(str(tmp_path)).directory == tmp_path
    with pytest.raises(InputNotFoundError, match="not 'hub', 'random', 'auto' or an existing folder"):
        parse_weights(str(tmp_path / "nope"))


def test_models_for_a_preset():
    names = [s.name for s in models_for("dinov2_vits14_reg4", "clip_vitb16_openai", "sam2.1_hiera_t")]
    assert names == ["dinov2_vits14_reg4", "clip_vitb16_openai", "sam2.1_hiera_t"]
    assert len(models_for("dinov2_vits14_reg4", "clip_vitb16_openai", "none")) == 2


def _mirror(tmp_path, names):
    """Fake originals served from file:// URLs."""
    mirror = tmp_path / "mirror"
    mirror.mkdir()
    urls = {}
    for name in names:
        src = mirror / CATALOG[name].local_file
        src.write_bytes(f"weights of {name}".encode())
        urls[name] = src.as_uri()
    return urls


def test_fetch_downloads_what_is_missing_and_check_sees_it(tmp_path):
    specs = [CATALOG["dinov2_vits14_reg4"], CATALOG["sam2.1_hiera_t"]]
    urls = _mirror(tmp_path, [s.name for s in specs])
    target = tmp_path / "weights"
    assert [s.present for s in check_weights(specs, target)] == [False, False]
    written = fetch_weights(specs, target, urls=urls, progress=False)
    assert sorted(p.name for p in written) == ["dinov2_vits14_reg4_pretrain.pth", "sam2.1_hiera_tiny.pt"]
    assert (target / "sam2.1_hiera_tiny.pt").read_bytes() == b"weights of sam2.1_hiera_t"
    assert all(s.present for s in check_weights(specs, target))
    assert fetch_weights(specs, target, urls=urls, progress=False) == []  # nothing left to fetch
    assert not [p for p in target.iterdir() if p.name.startswith(".") or "partial" in p.name]


def test_fetch_checks_the_known_digest(tmp_path):
    spec = CATALOG["clip_vitb16_openai"]
    urls = _mirror(tmp_path, [spec.name])
    assert spec.sha256_prefix  # OpenAI publishes the digest in the URL
    with pytest.raises(ModelLoadError, match=r"clip_vitb16_openai: download of .* failed"):
        fetch_weights([spec], tmp_path / "w", urls=urls, progress=False)
    assert not (tmp_path / "w" / spec.local_file).exists()
    good = hashlib.sha256(b"weights of clip_vitb16_openai").hexdigest()
    assert not good.startswith(spec.sha256_prefix)


def test_fetch_reports_unreachable_urls(tmp_path):
    spec = CATALOG["sam2.1_hiera_t"]
    with pytest.raises(ModelLoadError, match=r"sam2\.1_hiera_t: download of"):
        fetch_weights([spec], tmp_path, urls={spec.name: (tmp_path / "absent.pt").as_uri()}, progress=False)


def test_weights_check_cli_names_what_is_missing(tmp_path, capsys):
    (tmp_path / "sam2.1_hiera_tiny.pt").write_bytes(b"x")
    assert main(["weights", "check", str(tmp_path), "--preset", "small", "--json"]) == 1
    captured = capsys.readouterr()
    rows = {r["model"]: r["present"] for r in json.loads(captured.out)}
    assert rows == {"dinov2_vits14_reg4": False, "clip_vitb16_openai": False, "sam2.1_hiera_t": True}
    assert "missing in" in captured.err and "dinov2_vits14_reg4" in captured.err
    assert "weights fetch" in captured.err and captured.err.count("\n") == 1


def test_random_weights_are_announced_as_a_library_warning(caplog, capsys, cpu):
    """The library logs (logger ``otas_logs``) and prints nothing itself; the CLI shows the record
    as the ``warning: ...`` line it always printed."""
    from otas_logs.cli.app import _library_messages
    from otas_logs.models.weights import warn_random_weights

    with caplog.at_level("WARNING", logger="otas_logs"):
        warn_random_weights()
    assert [r.getMessage() for r in caplog.records] == [RANDOM_WEIGHTS_WARNING.removeprefix("warning: ")]
    assert capsys.readouterr().err == ""
    with _library_messages():
        warn_random_weights()
    assert capsys.readouterr().err == RANDOM_WEIGHTS_WARNING + "\n"


def test_auto_weights_fall_back_to_random_loudly_when_offline(monkeypatch, caplog):
    from otas_logs.models.weights import resolve_auto

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    specs = models_for("dinov2_vits14_reg4", "clip_vitb16_openai", "none")
    with caplog.at_level("WARNING", logger="otas_logs"):
        resolved = resolve_auto(parse_weights("auto"), specs)
    assert resolved.kind == "random"
    assert "RANDOM weights" in caplog.text
    assert resolve_auto(parse_weights("hub"), specs).kind == "hub"  # only auto is resolved


@pytest.fixture
def dead_hub(monkeypatch, tmp_path):
    """An empty hub cache and an endpoint that refuses connections (nothing listens on port 9)."""
    from huggingface_hub import constants

    from otas_logs.models import weights

    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setattr(constants, "ENDPOINT", "http://127.0.0.1:9")
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(tmp_path / "hub"))
    weights._answers.cache_clear()
    yield tmp_path / "hub"
    weights._answers.cache_clear()


def test_an_unreachable_hub_fails_at_once_when_nothing_is_cached(dead_hub, cpu):
    """Without the check the libraries retry for about 50 s before giving up."""
    import time

    from otas_logs.config import load_preset
    from otas_logs.models.build import build_encoders
    from otas_logs.models.weights import WeightsSource

    start = time.perf_counter()
    with pytest.raises(ModelLoadError, match="not in the hub cache, and the hub is unreachable") as info:
        build_encoders(load_preset("small", refine=False), WeightsSource("hub"), cpu)
    assert time.perf_counter() - start < 5.0
    assert "weights fetch" in str(info.value) and "--weights random" in str(info.value)


def test_cached_hub_weights_load_without_the_network(dead_hub, cpu):
    import timm
    import torch
    from safetensors.torch import save_file

    from otas_logs.models.dino import build_dinov2
    from otas_logs.models.weights import WeightsSource, seeded

    spec = CATALOG["dinov2_vits14_reg4"]
    with seeded(5):
        original = timm.create_model(spec.architecture, pretrained=False, num_classes=0)
    snapshot = dead_hub / f"models--{spec.hub_repo.replace('/', '--')}" / "snapshots" / ("0" * 40)
    snapshot.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in original.state_dict().items()}, snapshot / "model.safetensors")
    (snapshot.parents[1] / "refs").mkdir()
    (snapshot.parents[1] / "refs" / "main").write_text("0" * 40)
    loaded = build_dinov2(spec, WeightsSource("hub"), cpu, input_size_px=224)
    for name, value in original.state_dict().items():
        assert torch.equal(loaded.model.state_dict()[name], value), name
