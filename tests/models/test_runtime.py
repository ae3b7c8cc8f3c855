"""Runtime: freed CPU memory is kept for reuse once CPU models are built (glibc)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from otas_logs.config.preset import load_preset
from otas_logs.models import build, dino
from otas_logs.models.runtime import keep_freed_cpu_memory

# CLIP on 10 frames of 720p uint8 (as the pipeline passes them), twice: the page faults of the second
# batch. Its MLP blocks are 41 MB, over the 32 MiB glibc ever serves from its heap by itself:
# without kept memory each batch faults them in again. CLIP alone (the text encoder is the same
# model): building DINOv2 too made this the suite's slowest test.
_ENCODE = """
import resource, sys, torch
import otas_logs
import otas_logs.models.build as build
from otas_logs.models.runtime import keep_freed_cpu_memory
setup = otas_logs.resolve_models("small", refine=False, weights="random", device="cpu")
if sys.argv[1] == "keep":  # what build_encoders does for CPU models
    keep_freed_cpu_memory()
clip = build.build_text_encoder(setup.preset, setup.weights, setup.runtime, warn=False)
images = torch.randint(0, 256, (10, 3, 720, 1280), dtype=torch.uint8)
for _ in range(2):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    clip.encode_dense(images)
kept = sys.argv[1] == "keep" and keep_freed_cpu_memory()
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(*modes: str) -> list[tuple[bool, int]]:
    """Each mode in its own process, all at once (start-up is most of their time, on one core)."""
    runs = [
        subprocess.Popen([sys.executable, "-c", _ENCODE, mode], stdout=subprocess.PIPE, text=True)
        for mode in modes
    ]
    out = []
    for run in runs:
        stdout, _ = run.communicate(timeout=600)
        assert run.returncode == 0
        kept, faults = stdout.split()[-2:]
        out.append((kept == "True", int(faults)))
    return out


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_with_kept_memory_the_encoder_reuses_its_pages_batch_after_batch() -> None:
    (kept, faults), (_, plain) = _faults("keep", "plain")
    if not kept:
        pytest.skip("glibc's mallopt is not in effect here (another allocator, or OTAS_KEEP_FREED_MEMORY=0)")
    # measured: 0-7,600 faults kept, 180,000-230,000 not (glibc's heap still grows now and then)
    assert plain > 50_000 and faults < plain / 5


def test_the_environment_can_leave_the_allocator_alone(monkeypatch) -> None:
    monkeypatch.setenv("OTAS_KEEP_FREED_MEMORY", "0")
    keep_freed_cpu_memory.cache_clear()
    try:
        assert keep_freed_cpu_memory() is False
    finally:
        keep_freed_cpu_memory.cache_clear()


def test_building_cpu_models_keeps_freed_memory(monkeypatch, cpu, random_weights) -> None:
    calls: list[int] = []
    monkeypatch.setattr(build, "keep_freed_cpu_memory", lambda: calls.append(1) or True)
    monkeypatch.setattr(dino, "build_dinov2", lambda *a, **k: None)
    monkeypatch.setattr(build, "_clip", lambda *a, **k: None)
    build.build_encoders(load_preset("small").without_refiner(), random_weights, cpu, warn=False)
    assert calls == [1]
