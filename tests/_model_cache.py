"""One build of each random-weight model per test session.

Most command tests run ``--weights random``: each run builds DINOv2, CLIP and perhaps SAM 2.1 with
the same seeded weights again (2-8 s on a 2-core CPU). The builders are wrapped here so that equal
builds (same catalog entry, seed, device, precision and options) return the model built first.
Only seeded random weights are shared: hub and folder builds read files a test may change, and
must fail or succeed as the test arranges. Each caller gets a shallow copy of the encoder (its own
text-embedding cache) around the shared, inference-only torch module.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable, Iterator
from typing import Any

import pytest

# (module, builder): the functions otas_logs.models.build calls at build time
BUILDERS = (
    ("otas_logs.models.dino", "build_dinov2"),
    ("otas_logs.models.clip", "build_clip"),
    ("otas_logs.models.sam2_refiner", "build_sam2_refiner"),
)


def shared(builder: Callable[..., Any], built: dict[tuple, Any]) -> Callable[..., Any]:
    @functools.wraps(builder)
    def build(spec: Any, source: Any, runtime: Any, **options: Any) -> Any:
        if source.kind != "random":
            return builder(spec, source, runtime, **options)
        key = (builder.__name__, spec, source, runtime, tuple(sorted(options.items())))
        if key not in built:
            built[key] = builder(spec, source, runtime, **options)
        model = copy.copy(built[key])
        if hasattr(model, "_text_cache"):  # ClipEncoder: what it has encoded is its own
            model._text_cache = {}
        return model

    return build


@pytest.fixture(scope="session", autouse=True)
def shared_random_models() -> Iterator[dict[tuple, Any]]:
    import importlib

    built: dict[tuple, Any] = {}
    with pytest.MonkeyPatch.context() as patch:
        for module_name, name in BUILDERS:
            module = importlib.import_module(module_name)
            patch.setattr(module, name, shared(getattr(module, name), built))
        yield built
