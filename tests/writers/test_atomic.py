from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from otas_logs.errors import InputLogError, OutputError, OutputExistsError, UsageError
from otas_logs.writers.atomic import atomic_output, check_job_outputs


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
    with pytest.raises(OutputExistsError, match="`overwrite`"), atomic_output(final):
        pass
    assert final.read_bytes() == b"old"
    with atomic_output(final, overwrite=True) as tmp:
        tmp.write_bytes(b"new")
    assert final.read_bytes() == b"new"
    with pytest.raises(UsageError, match="is a directory"), atomic_output(tmp_path):
        pass


@pytest.mark.parametrize(
    ("error", "reason"),
    [
        (OSError(errno.EFBIG, "File too large"), "File too large: the file-size limit (ulimit -f)"),
        (OSError(errno.ENOSPC, "No space left on device"), "No space left on device"),
        # how the annotation writer thread hands its failure to the model loop
        (RuntimeError("writer failed: [Errno 27] File too large"), "File too large: the file-size limit"),
    ],
)
def test_a_refused_write_names_the_output_and_leaves_no_temporary(tmp_path, error, reason):
    final = tmp_path / "out.mcap"
    with pytest.raises(OutputError) as caught, atomic_output(final) as tmp:
        tmp.write_bytes(b"half")
        if isinstance(error, RuntimeError):
            raise error from OSError(errno.EFBIG, "File too large")
        raise error
    assert str(caught.value).startswith(f"{final}: cannot be written: {reason}")
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_folder_names_the_output_and_the_folder(tmp_path, monkeypatch):
    final = tmp_path / "sub" / "out.mcap"

    def refuse(self, *args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refuse)
    with pytest.raises(OutputError, match=r"out\.mcap: cannot be written: Permission denied \(.*sub\)$"):
        with atomic_output(final):
            pass


def test_errors_about_other_files_pass_through(tmp_path):
    with pytest.raises(PermissionError), atomic_output(tmp_path / "out.mcap"):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "input.mcap"))
    with pytest.raises(InputLogError), atomic_output(tmp_path / "out.mcap"):
        raise InputLogError("input.mcap: truncated") from OSError(errno.EFBIG, "File too large")
    assert list(tmp_path.iterdir()) == []


def test_outputs_may_not_be_inputs_by_any_name(tmp_path):
    log = tmp_path / "run.mcap"
    log.write_bytes(b"log")
    (tmp_path / "link.mcap").symlink_to(log)
    os.link(log, tmp_path / "hard.mcap")
    for alias in ("link.mcap", "hard.mcap", "./run.mcap"):
        with pytest.raises(UsageError, match="output would overwrite the input log"):
            check_job_outputs([log], [tmp_path / alias], overwrite=True)
    with pytest.raises(UsageError, match="must name different files"):
        check_job_outputs([log], [tmp_path / "a.mcap", tmp_path / "." / "a.mcap"], overwrite=True)
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    check_job_outputs([log], [loop], overwrite=True)  # a symlink loop is no input: no error
    assert log.read_bytes() == b"log"
