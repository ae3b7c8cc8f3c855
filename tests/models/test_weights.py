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
from tests._stored import edit_provenance, rewrite_mcap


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
    assert (
        capsys.readouterr().err
        == "warning: --weights random" + RANDOM_WEIGHTS_WARNING.split("`", 2)[2] + "\n"
    )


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
    assert "weights fetch" in str(info.value) and "`weights='random'`" in str(info.value)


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


# Provenance says which weights made a file, never where to load them from (issue 31, section 1).

_ORIGINAL = hashlib.sha256(b"the checkpoint that made it").hexdigest()


def _made_with(tmp_path, **record):
    from otas_logs.formats.provenance import Provenance

    return Provenance(record, tmp_path / "made.otas.mcap")


def _resolve(made_with, **options):
    """``resolve_models`` as ``prompt`` calls it for ``made_with`` (nothing is loaded)."""
    from otas_logs.jobs.setup import resolve_models

    return resolve_models(None, **{"refine": False, "device": "cpu", "made_with": made_with, **options})


def _one_line_error(info, path):
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    return message


@pytest.mark.parametrize("folder", ["dir:.", "dir:/etc", "dir:/dev", "dir:../../x"])
def test_a_folder_named_in_provenance_is_never_followed(folder, tmp_path, monkeypatch):
    """`dir:.` resolved against the working folder and opened a planted ViT-B-16.pt."""
    import torch

    monkeypatch.chdir(tmp_path)
    (tmp_path / "ViT-B-16.pt").write_bytes(b"planted")
    opened = []
    monkeypatch.setattr(torch.jit, "load", lambda *a, **k: opened.append(a))
    monkeypatch.setattr(torch, "load", lambda *a, **k: opened.append(a))
    made_with = _made_with(tmp_path, weights=folder, weights_files={"ViT-B-16.pt": _ORIGINAL})
    with pytest.raises(ModelLoadError) as info:
        _resolve(made_with)
    message = _one_line_error(info, made_with.source)
    assert "was made with a folder of checkpoints" in message and "`weights` DIR" in message
    assert f"ViT-B-16.pt (SHA-256 {_ORIGINAL[:12]}...)" in message and "`weights='hub'`" in message
    assert opened == []


def test_the_folder_error_names_every_file_needed_and_what_is_not_recorded(tmp_path):
    made_with = _made_with(tmp_path, weights="dir:/w", weights_files=None)
    with pytest.raises(ModelLoadError) as info:
        _resolve(made_with, refine=True)  # small: CLIP and SAM 2.1 Hiera-T
    message = _one_line_error(info, made_with.source)
    assert "ViT-B-16.pt (no SHA-256 recorded), sam2.1_hiera_tiny.pt (no SHA-256 recorded)" in message


def test_a_prompt_output_names_the_digests_of_the_log_it_reprompted(tmp_path):
    """`prompt` records its weights and the source's provenance, whose files made the tokens."""
    made_with = _made_with(
        tmp_path,
        weights="dir:/w",
        source_provenance={"weights": "dir:/w", "weights_files": {"ViT-B-16.pt": _ORIGINAL}},
    )
    with pytest.raises(ModelLoadError, match=rf"ViT-B-16\.pt \(SHA-256 {_ORIGINAL[:12]}\.\.\.\)"):
        _resolve(made_with)


@pytest.mark.parametrize(
    ("record", "kind", "seed"),
    [
        ({"weights": "hub"}, "hub", 0),
        ({}, "hub", 0),  # files older than the record: the hub
        ({"weights": "random", "weights_seed": 5}, "random", 5),
        ({"weights": "random", "weights_seed": 2**63 - 1}, "random", 2**63 - 1),
        ({"weights": "random", "weights_seed": None}, "random", 0),
        ({"source_provenance": {"weights": "random", "weights_seed": 7}}, "random", 7),
    ],
)
def test_random_and_hub_weights_in_provenance_are_followed(record, kind, seed, tmp_path):
    weights = _resolve(_made_with(tmp_path, **record)).weights
    assert (weights.kind, weights.seed, weights.directory) == (kind, seed, None)


@pytest.mark.parametrize("seed", [2**70, 2**63, -1, True, 1.5, "7", [1]])
def test_a_stored_seed_out_of_range_is_one_line(seed, tmp_path):
    """2**70 failed in torch.manual_seed with `Overflow when unpacking long long`; a bool, float or
    text became a seed (or seed 0) silently."""
    from otas_logs.errors import InputLogError

    made_with = _made_with(tmp_path, weights="random", weights_seed=seed)
    with pytest.raises(InputLogError) as info:
        _resolve(made_with)
    message = _one_line_error(info, made_with.source)
    assert f"'weights_seed' is {seed!r}, not an integer in [0, 2**63-1]" in message


def test_seeded_refuses_a_seed_torch_cannot_take():
    from otas_logs.models.weights import seeded

    with pytest.raises(ModelLoadError, match=r"^weights seed 1180591620717411303424: not an integer in"):
        with seeded(2**70):
            pass


@pytest.mark.parametrize("kind", ["s3://bucket/weights", "auto", 5])
def test_an_unknown_weights_kind_in_provenance_is_one_line(kind, tmp_path):
    from otas_logs.errors import InputLogError

    made_with = _made_with(tmp_path, weights=kind)
    with pytest.raises(InputLogError) as info:
        _resolve(made_with)
    assert f"provenance 'weights' is {kind!r}, not 'hub', 'random'" in _one_line_error(info, made_with.source)


def _folder(tmp_path, content):
    folder = tmp_path / "weights"
    folder.mkdir()
    (folder / "ViT-B-16.pt").write_bytes(content)
    return folder


@pytest.mark.parametrize("nested", [False, True], ids=["annotated", "prompt-output"])
def test_an_explicit_folder_is_checked_against_the_recorded_digests_before_loading(nested, tmp_path):
    folder = _folder(tmp_path, b"another checkpoint")
    record = {"weights": "dir:/elsewhere", "weights_files": {"ViT-B-16.pt": _ORIGINAL}}
    made_with = _made_with(
        tmp_path, **({"weights": "dir:/x", "source_provenance": record} if nested else record)
    )
    with pytest.raises(ModelLoadError) as info:
        _resolve(made_with, weights=str(folder))
    message = _one_line_error(info, made_with.source)
    actual = hashlib.sha256(b"another checkpoint").hexdigest()
    assert (
        f"was made with ViT-B-16.pt of SHA-256 {_ORIGINAL[:12]}..., but {folder / 'ViT-B-16.pt'}" in message
    )
    assert f"has {actual[:12]}..." in message


def test_an_explicit_folder_with_the_recorded_files_is_used(tmp_path, caplog):
    folder = _folder(tmp_path, b"the checkpoint that made it")
    made_with = _made_with(tmp_path, weights="dir:/elsewhere", weights_files={"ViT-B-16.pt": _ORIGINAL})
    with caplog.at_level("WARNING", logger="otas_logs"):
        setup = _resolve(made_with, weights=str(folder))
    assert setup.weights.directory == folder and caplog.records == []


def test_an_explicit_folder_without_recorded_digests_loads_with_a_warning(tmp_path, caplog):
    """The user chose the folder: their trust decision, said once."""
    folder = _folder(tmp_path, b"x")
    made_with = _made_with(tmp_path, weights="dir:/elsewhere")
    with caplog.at_level("WARNING", logger="otas_logs"):
        setup = _resolve(made_with, weights=str(folder))
    assert setup.weights.directory == folder
    unchecked = f"its provenance records no SHA-256 of ViT-B-16.pt: loading them from {folder} unchecked"
    assert [r.getMessage() for r in caplog.records] == [f"{made_with.source}: {unchecked}"]


def test_malformed_recorded_digests_are_one_line(tmp_path):
    from otas_logs.errors import InputLogError

    made_with = _made_with(tmp_path, weights="dir:/w", weights_files={"ViT-B-16.pt": "abc\n"})
    with pytest.raises(InputLogError) as info:
        _resolve(made_with, weights=str(_folder(tmp_path, b"x")))
    assert "'weights_files' must map file names to SHA-256 digests" in _one_line_error(info, made_with.source)


# The same through `otas-logs prompt`, on an annotated log whose provenance was rewritten.


@pytest.fixture(scope="module")
def random_log(sample_bag, tmp_path_factory):
    from tests.jobs._mcap import RANDOM

    out = tmp_path_factory.mktemp("weights_prompt") / "run.otas.mcap"
    assert (
        main(["annotate", str(sample_bag), "-o", str(out), *RANDOM, "--max-frames", "2", "--prompt", "road"])
        == 0
    )
    return out


@pytest.fixture
def loads(monkeypatch):
    """Every torch.load / torch.jit.load call, refused."""
    import torch

    calls = []

    def refuse(*args, **kwargs):
        calls.append(args[0])
        raise AssertionError(f"loaded {args[0]}")

    monkeypatch.setattr(torch.jit, "load", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    return calls


def test_prompt_never_opens_a_checkpoint_its_input_points_at(
    random_log, tmp_path, monkeypatch, capsys, loads
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ViT-B-16.pt").write_bytes(b"planted")
    crafted = edit_provenance(weights="dir:.", weights_files={"ViT-B-16.pt": _ORIGINAL})
    log = rewrite_mcap(random_log, tmp_path / "crafted.mcap", metadata=crafted)
    prompt = ["prompt", str(log), "-o", str(tmp_path / "out.mcap"), "--device", "cpu", "--prompt", "x"]
    capsys.readouterr()
    assert main(prompt) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {log}: was made with a folder of checkpoints")
    assert f"pass --weights DIR with ViT-B-16.pt (SHA-256 {_ORIGINAL[:12]}...)" in err
    # the user's folder is checked first: the planted file is not the one recorded
    assert main([*prompt, "--weights", "."]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"was made with ViT-B-16.pt of SHA-256 {_ORIGINAL[:12]}..., but" in err
    assert loads == [] and not (tmp_path / "out.mcap").exists()


def test_prompt_with_a_stored_seed_out_of_range_is_one_line(random_log, tmp_path, capsys):
    log = rewrite_mcap(random_log, tmp_path / "seed.mcap", metadata=edit_provenance(weights_seed=2**70))
    capsys.readouterr()
    assert main(["prompt", str(log), "-o", str(tmp_path / "o.mcap"), "--device", "cpu", "--prompt", "x"]) == 1
    err = capsys.readouterr().err
    assert err == (
        f"error: {log}: provenance 'weights_seed' is 1180591620717411303424, not an integer in [0, 2**63-1]\n"
    )


def test_cached_hub_sam2_weights_load_through_the_weights_only_reader(dead_hub, cpu, sam_tiny, monkeypatch):
    """otas-logs reads SAM 2.1's hub .pt itself (weights_only=True), whatever sam2's loader does."""
    import torch

    from otas_logs.models.sam2_refiner import build_sam2_refiner
    from otas_logs.models.weights import WeightsSource

    spec = CATALOG["sam2.1_hiera_t"]
    snapshot = dead_hub / f"models--{spec.hub_repo.replace('/', '--')}" / "snapshots" / ("0" * 40)
    snapshot.mkdir(parents=True)
    torch.save({"model": sam_tiny.model.state_dict()}, snapshot / spec.hub_files[0])
    (snapshot.parents[1] / "refs").mkdir()
    (snapshot.parents[1] / "refs" / "main").write_text("0" * 40)
    reads, load = [], torch.load

    def weights_only_load(*args, **kwargs):
        reads.append(kwargs.get("weights_only"))
        return load(*args, **kwargs)

    monkeypatch.setattr(torch, "load", weights_only_load)
    loaded = build_sam2_refiner(spec, WeightsSource("hub"), cpu)
    assert reads == [True]
    for name, value in sam_tiny.model.state_dict().items():
        assert torch.equal(loaded.model.state_dict()[name], value), name
