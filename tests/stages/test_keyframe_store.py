"""Keyframes held for a window's joint passes: in memory up to the budget, then spilled to a file
that is read back as it was written and removed on close."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.errors import OutputError
from otas_logs.stages.keyframe_store import KeyframeRecord, KeyframeStore


def _record(seed: int) -> KeyframeRecord:
    rng = np.random.default_rng(seed)
    return KeyframeRecord(
        vision=rng.normal(size=(3, 4, 8)).astype(np.float32),
        language=rng.normal(size=(2, 3, 6)).astype(np.float32),
        points_world_m=rng.normal(size=(16, 3)).astype(np.float32),
        valid=rng.random(16) > 0.3,
        colors_rgb=(rng.random((16, 3)) * 255).astype(np.float32),
    )


def _same(a: KeyframeRecord, b: KeyframeRecord) -> bool:
    return all(
        np.array_equal(getattr(a, f), getattr(b, f)) and getattr(a, f).dtype == getattr(b, f).dtype
        for f in ("vision", "language", "points_world_m", "valid", "colors_rgb")
    )


def test_records_past_the_budget_are_spilled_and_read_back_in_order(tmp_path):
    records = [_record(i) for i in range(5)]
    with KeyframeStore(2 * records[0].nbytes, tmp_path) as store:
        for r in records:
            store.append(r)
        assert len(store) == 5 and store.spilled == 3 and store.held_bytes == 2 * records[0].nbytes
        folder = store.folder
        assert folder is not None and folder.parent == tmp_path and folder.name.startswith(".otas-spill-")
        assert (folder / "keyframes.bin").stat().st_size == 3 * records[0].nbytes
        for _ in range(2):  # the joint passes read the records several times
            back = list(store)
            assert all(_same(a, b) for a, b in zip(back, records, strict=True))
        assert back[4].vision.flags.writeable  # torch.from_numpy wants writable arrays
        store.clear()  # the window is done: the next one starts empty
        assert len(store) == 0 and (folder / "keyframes.bin").stat().st_size == 0
        store.append(records[0])
        assert _same(next(iter(store)), records[0])
    assert not folder.exists() and list(tmp_path.iterdir()) == []


def test_within_the_budget_nothing_touches_the_disk(tmp_path):
    with KeyframeStore(10**9, tmp_path) as store:
        store.append(_record(0))
        assert store.spilled == 0 and store.folder is None
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_spill_folder_is_one_error_naming_it(tmp_path):
    missing = tmp_path / "gone"
    with KeyframeStore(0, missing) as store, pytest.raises(OutputError, match="gone: cannot create a folder"):
        store.append(_record(0))
