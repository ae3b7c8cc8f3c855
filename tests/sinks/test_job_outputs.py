"""JobOutputs: one job's outputs appear together when it completes and not at all when it fails."""

from __future__ import annotations

import contextlib

import pytest

from otas_logs.errors import OutputExistsError
from otas_logs.formats.provenance import PROVENANCE_RECORD, Provenance
from otas_logs.sinks.job_outputs import JobOutputs


class _Recording:
    """Stands in for a recording: notes its arguments and whether it was closed with its file there."""

    def __init__(self, path, *, recording_id, provenance, cameras=()):
        self.path, self.recording_id, self.provenance, self.cameras = path, recording_id, provenance, cameras
        self.closed_with_file: list[bool] = []
        path.write_bytes(b"rrd")

    def close(self):
        self.closed_with_file.append(self.path.exists())


def test_the_outputs_appear_when_the_job_completes(tmp_path):
    out, rrd = tmp_path / "run.otas.mcap", tmp_path / "run.rrd"
    seen = []

    @contextlib.contextmanager
    def progress(total, what):
        seen.append((total, what))
        yield lambda: seen.append("frame")

    with JobOutputs(Provenance({"command": "annotate"}), overwrite=False, progress=progress) as outputs:
        stream = outputs.open(out)
        stream.write(b"mcap")
        recording = outputs.recording(rrd, _Recording, cameras=["/cam"])
        advance = outputs.progress(3, "annotate")
        advance()
        outputs.add_provenance(frames=1)
        assert not out.exists() and not rrd.exists()  # under temporary names until the end
        metadata = outputs.metadata()
    assert out.read_bytes() == b"mcap" and rrd.read_bytes() == b"rrd"
    assert recording is not None and recording.closed_with_file == [True]  # closed before the rename
    assert recording.cameras == ["/cam"] and recording.provenance.command == "annotate"
    assert recording.recording_id == outputs.recording_id
    assert seen == [(3, "annotate"), "frame"]
    assert (
        metadata[PROVENANCE_RECORD]["frames"] == "1" and metadata[PROVENANCE_RECORD]["command"] == "annotate"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.otas.mcap", "run.rrd"]


def test_a_failed_job_leaves_nothing_and_stops_what_it_started(tmp_path):
    out, rrd = tmp_path / "run.otas.mcap", tmp_path / "run.rrd"
    aborted = []
    with pytest.raises(RuntimeError, match="the model failed"):
        with JobOutputs(Provenance({}), overwrite=False) as outputs:
            outputs.open(out).write(b"half")
            recording = outputs.recording(rrd, _Recording)
            outputs.callback(lambda: aborted.append(True))  # the writer's abort
            raise RuntimeError("the model failed")
    assert aborted == [True] and recording is not None and recording.closed_with_file == [True]
    assert list(tmp_path.iterdir()) == []  # no output, no temporary


def test_no_recording_asked_for_is_none(tmp_path):
    with JobOutputs(Provenance({}), overwrite=False) as outputs:
        assert outputs.recording(None, _Recording) is None


def test_an_existing_output_is_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "run.otas.mcap"
    out.write_bytes(b"theirs")
    with pytest.raises(OutputExistsError, match="output exists"):
        with JobOutputs(Provenance({}), overwrite=False) as outputs:
            outputs.open(out)
    assert out.read_bytes() == b"theirs"
    with JobOutputs(Provenance({}), overwrite=True) as outputs:
        outputs.open(out).write(b"ours")
    assert out.read_bytes() == b"ours"
