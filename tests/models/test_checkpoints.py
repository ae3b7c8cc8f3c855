"""Original-format checkpoints (Meta DINOv2 .pth, OpenAI TorchScript .pt, SAM 2.1 .pt), made here from
random weights in the original key layout, load through --weights DIR and reproduce the model."""

from __future__ import annotations

import pytest
import torch

from otas_logs.errors import ModelLoadError
from otas_logs.models.catalog import CATALOG
from otas_logs.models.weights import WeightsSource, seeded
from tests.models._checkpoints import meta_dinov2_state, openai_clip_state, torchscript_archive


def test_meta_dinov2_checkpoint_loads_and_matches(tmp_path, cpu):
    import timm

    from otas_logs.models.dino import Dinov2Encoder, build_dinov2

    with seeded(11):
        original = timm.create_model("vit_small_patch14_reg4_dinov2", pretrained=False, num_classes=0)
        cls_pos = torch.randn(1, 1, 384) * 0.02
    torch.save(meta_dinov2_state(original, cls_pos), tmp_path / "dinov2_vits14_reg4_pretrain.pth")

    loaded = build_dinov2(
        CATALOG["dinov2_vits14_reg4"], WeightsSource("dir", tmp_path), cpu, input_size_px=224
    )
    reference = Dinov2Encoder(original, cpu, input_size_px=224, model_id="in-memory")
    images = torch.rand(2, 3, 120, 160)
    assert torch.allclose(loaded.encode(images), reference.encode(images), atol=1e-5)


def test_openai_torchscript_clip_checkpoint_loads_and_matches(tmp_path, cpu, monkeypatch):
    import open_clip

    from otas_logs.models.clip import ClipEncoder, build_clip

    with seeded(12):
        original = open_clip.create_model("ViT-B-16", pretrained=None, force_quick_gelu=True)
    # OpenAI ships fp16 weights plus three hyper-parameter entries in a TorchScript archive.
    torchscript_archive(openai_clip_state(original), tmp_path / "ViT-B-16.pt")
    with torch.no_grad():
        for p in original.parameters():
            p.copy_(p.half().float())  # the same rounding the archive went through

    source = WeightsSource("dir", tmp_path)
    monkeypatch.setattr(torch.jit, "load", _never)  # read as data: torch.jit.load runs the archive's code
    loaded = build_clip(CATALOG["clip_vitb16_openai"], source, cpu, short_side_px=224, normalization="clip")
    reference = ClipEncoder(original, cpu, short_side_px=224, normalization="clip", model_id="in-memory")
    images = torch.rand(1, 3, 120, 160)
    assert torch.allclose(loaded.encode_dense(images), reference.encode_dense(images), atol=1e-4)
    assert torch.allclose(loaded.encode_text(["road"]), reference.encode_text(["road"]), atol=1e-5)


def test_sam2_checkpoint_loads_from_a_folder(tmp_path, cpu, sam_tiny):
    from otas_logs.models.sam2_refiner import build_sam2_refiner

    torch.save({"model": sam_tiny.model.state_dict()}, tmp_path / "sam2.1_hiera_tiny.pt")
    loaded = build_sam2_refiner(CATALOG["sam2.1_hiera_t"], WeightsSource("dir", tmp_path), cpu)
    images = torch.rand(1, 3, 96, 128)
    a, b = loaded.embed(images), sam_tiny.embed(images)
    assert torch.allclose(a.image_embed, b.image_embed, atol=1e-5)


def test_a_missing_checkpoint_names_the_file_and_both_remedies(tmp_path, cpu):
    from otas_logs.models.dino import build_dinov2

    with pytest.raises(ModelLoadError) as info:
        build_dinov2(CATALOG["dinov2_vits14_reg4"], WeightsSource("dir", tmp_path), cpu, input_size_px=224)
    message = str(info.value)
    assert "dinov2_vits14_reg4_pretrain.pth" in message
    assert "weights fetch" in message and "`weights='random'`" in message


def test_a_wrong_checkpoint_is_a_clear_error(tmp_path, cpu):
    from otas_logs.models.dino import build_dinov2

    torch.save({"something": torch.zeros(3)}, tmp_path / "dinov2_vits14_reg4_pretrain.pth")
    with pytest.raises(ModelLoadError, match="not a DINOv2"):
        build_dinov2(CATALOG["dinov2_vits14_reg4"], WeightsSource("dir", tmp_path), cpu, input_size_px=224)


def test_provenance_hashes_the_checkpoint_files_used(tmp_path, cpu, random_encoders):
    import dataclasses
    import hashlib

    (tmp_path / "dinov2_vits14_reg4_pretrain.pth").write_bytes(b"a")
    (tmp_path / "ViT-B-16.pt").write_bytes(b"b")
    encoders = dataclasses.replace(
        random_encoders,
        weights=WeightsSource("dir", tmp_path),
        model_names=("dinov2_vits14_reg4", "clip_vitb16_openai"),
    )
    files = encoders.provenance()["weights_files"]
    assert files == {
        "dinov2_vits14_reg4_pretrain.pth": hashlib.sha256(b"a").hexdigest(),
        "ViT-B-16.pt": hashlib.sha256(b"b").hexdigest(),
    }
    assert random_encoders.provenance()["weights_files"] is None


def _never(*args, **kwargs):
    raise AssertionError(f"torch.jit.load({args[0]!r}) called")


# Checkpoints are read without running code from them (issue 31, section 1).


class _Loud(torch.nn.Module):
    """A TorchScript module whose own __setstate__ runs while torch.jit.load reads it."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("w", torch.ones(2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x

    @torch.jit.export
    def __getstate__(self) -> tuple[torch.Tensor, bool]:
        return (self.w, self.training)

    @torch.jit.export
    def __setstate__(self, state: tuple[torch.Tensor, bool]) -> None:
        print("code from the checkpoint ran")
        self.w = state[0]
        self.training = state[1]


def test_a_torchscript_archive_with_code_that_runs_at_load_is_refused(tmp_path, capfd):
    import warnings

    from otas_logs.models.clip import read_openai_checkpoint

    path = tmp_path / "ViT-B-16.pt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        torch.jit.save(torch.jit.script(_Loud()), str(path))
        torch.jit.load(str(path))  # what the old reader did
    assert "code from the checkpoint ran" in capfd.readouterr().out
    with pytest.raises(ModelLoadError) as info:
        read_openai_checkpoint(path)
    message = str(info.value)
    assert (
        message.startswith(f"{path}: not read as a plain TorchScript checkpoint")
        and "__setstate__" in message
    )
    assert "\n" not in message and capfd.readouterr().out == ""


def test_the_tensors_of_a_torchscript_archive_are_read_as_data(tmp_path, monkeypatch):
    from otas_logs.models.clip import read_openai_checkpoint

    state = {"visual.proj": torch.randn(3, 2).half(), "a.b.c": torch.arange(6.0)[1:5], "n": torch.tensor(77)}
    torchscript_archive(state, tmp_path / "ViT-B-16.pt")
    monkeypatch.setattr(torch.jit, "load", _never)
    read = read_openai_checkpoint(tmp_path / "ViT-B-16.pt")
    assert read.keys() == state.keys()
    assert all(torch.equal(read[k], v.float()) for k, v in state.items())


class _Storage:
    """Stands for stored array 0 (``values`` float32 values) in a hand-written archive pickle."""

    def __init__(self, values: int) -> None:
        self.values = values


class _View:
    def __init__(self, *args) -> None:
        self.args = args

    def __reduce__(self):
        from collections import OrderedDict

        return (torch._utils._rebuild_tensor_v2, (*self.args, False, OrderedDict()))


class _Calls:
    """A pickle that would create ``marker`` (a folder) if the reader called what it names."""

    def __init__(self, marker) -> None:
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.makedirs, (str(self.marker),))


def _crafted_archive(path, root, *, compress=False):
    """A zip laid out as torch.jit.save writes one, around the pickle of ``root``."""
    import io
    import pickle
    import zipfile

    class Pickler(pickle.Pickler):
        def persistent_id(self, obj):
            if isinstance(obj, _Storage):
                return ("storage", torch.FloatStorage, "0", "cpu", obj.values)
            return None

    data = io.BytesIO()
    Pickler(data, protocol=2).dump(root)
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method) as archive:
        archive.writestr("m/data.pkl", data.getvalue())
        archive.writestr("m/data/0", torch.arange(4.0).numpy().tobytes())
        archive.writestr("m/constants.pkl", pickle.dumps((), protocol=2))
    return path


@pytest.mark.parametrize(
    ("root", "compress", "reason"),
    [
        (None, False, "references os.makedirs"),
        ({"w": _View(_Storage(4), 0, (8,), (1,))}, False, "out of bounds"),
        ({"w": _View(_Storage(4), 0, (10**6, 10**6), (0, 0))}, False, "over a stored array of 4"),
        ({"w": _View(_Storage(4), 0, (4,), (1,))}, True, "is compressed"),
    ],
    ids=["a-call", "outside-the-array", "zero-strides", "compressed"],
)
def test_a_crafted_torchscript_archive_is_refused_in_one_line(tmp_path, root, compress, reason):
    from otas_logs.models.clip import read_openai_checkpoint

    marker = tmp_path / "marker"
    path = _crafted_archive(
        tmp_path / "ViT-B-16.pt", _Calls(marker) if root is None else root, compress=compress
    )
    with pytest.raises(ModelLoadError) as info:
        read_openai_checkpoint(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and reason in message and "\n" not in message
    assert not marker.exists()


@pytest.mark.parametrize("model", ["dinov2_vits14_reg4", "clip_vitb16_openai", "sam2.1_hiera_t"])
def test_a_pickled_checkpoint_that_calls_code_is_refused(tmp_path, cpu, model):
    """.pth / .pt state dicts are read with torch's weights-only unpickler, by otas-logs itself."""
    from otas_logs.models.build import build_refiner, build_text_encoder
    from otas_logs.models.dino import build_dinov2

    spec = CATALOG[model]
    marker = tmp_path / "marker"
    torch.save({"model": {"w": _Calls(marker)}}, tmp_path / spec.local_file)
    source = WeightsSource("dir", tmp_path)
    with pytest.raises(ModelLoadError) as info:
        if model.startswith("dinov2"):
            build_dinov2(spec, source, cpu, input_size_px=224)
        else:
            from otas_logs.config import load_preset

            preset = load_preset("small")
            (build_text_encoder if model.startswith("clip") else build_refiner)(preset, source, cpu)
    message = str(info.value)
    assert message.startswith(f"{tmp_path / spec.local_file}: not a plain pickled checkpoint")
    assert "os.makedirs" in message and "\n" not in message and "weights_only" not in message
    assert not marker.exists()
