from __future__ import annotations

import pytest

from otas_logs.errors import OutputExistsError, UsageError
from otas_logs.sinks.atomic import atomic_output


def test_output_appears_only_when_complete(tmp_path):
    final = tmp_path / "sub" / "out.mcap"
    with atomic_output(final) as tmp:
        tmp.write_bytes(b"data")
        assert not final.exists() and tmp.parent == final.parent
    assert final.read_bytes() == b"data"
    assert list(final.parent.iterdir()) == [final]


def test_failure_leaves_nothing(tmp_path):
    final = tmp_path / "out.mcap"
    with pytest.raises(RuntimeError), atomic_output(final) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("crash")
    assert list(tmp_path.iterdir()) == []


def test_existing_output_is_refused_unless_overwriting(tmp_path):
    final = tmp_path / "out.mcap"
    final.write_bytes(b"old")
    with pytest.raises(OutputExistsError, match="--overwrite"), atomic_output(final):
        pass
    assert final.read_bytes() == b"old"
    with atomic_output(final, overwrite=True) as tmp:
        tmp.write_bytes(b"new")
    assert final.read_bytes() == b"new"
    with pytest.raises(UsageError, match="is a directory"), atomic_output(tmp_path):
        pass
