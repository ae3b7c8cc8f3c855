"""Runtime: freed CPU memory is kept for reuse once CPU models are built (glibc)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from otas_logs.config.preset import load_preset
from otas_logs.models import build, dino
from otas_logs.models.runtime import keep_freed_cpu_memory

# CLIP on a batch of 8 frames of 720p, three times: the page faults of the last batch. Its blocks are
# 33 MB, over the 32 MB glibc ever serves from its heap by itself: without kept memory, each batch
# faults tens of thousands of pages again.
_ENCODE = """
import resource, sys, torch
import otas_logs
import otas_logs.models.build as build
if sys.argv[1] == "plain":
    build.keep_freed_cpu_memory = lambda: False
setup = otas_logs.resolve_models("small", refine=False, weights="random", device="cpu")
clip = setup.build(warn=False).language
images = torch.rand(8, 3, 720, 1280)
for _ in range(3):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    clip.encode_dense(images)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _ENCODE, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_with_kept_memory_the_encoder_reuses_its_pages_batch_after_batch() -> None:
    assert _faults("keep") < 1_000
    assert _faults("plain") > 5_000


def test_keeping_freed_memory_is_done_once() -> None:
    assert keep_freed_cpu_memory() is keep_freed_cpu_memory()


def test_building_cpu_models_keeps_freed_memory(monkeypatch, cpu, random_weights) -> None:
    calls: list[int] = []
    monkeypatch.setattr(build, "keep_freed_cpu_memory", lambda: calls.append(1) or True)
    monkeypatch.setattr(dino, "build_dinov2", lambda *a, **k: None)
    monkeypatch.setattr(build, "_clip", lambda *a, **k: None)
    build.build_encoders(load_preset("small").without_refiner(), random_weights, cpu, warn=False)
    assert calls == [1]
