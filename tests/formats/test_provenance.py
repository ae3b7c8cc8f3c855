"""Provenance: one typed record written as MCAP metadata and read back as input."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from mcap.writer import Writer

from otas_logs.errors import InputLogError
from otas_logs.formats.provenance import (
    PROVENANCE_RECORD,
    PROVENANCE_VERSION,
    Provenance,
    read_provenance,
)


def _write(path: Path, metadata: dict[str, str]) -> Path:
    stream = io.BytesIO()
    writer = Writer(stream)
    writer.start()
    writer.add_metadata(PROVENANCE_RECORD, metadata)
    writer.finish()
    path.write_bytes(stream.getvalue())
    return path


def test_a_record_round_trips_through_mcap_metadata(tmp_path):
    written = Provenance(
        {
            "provenance_version": PROVENANCE_VERSION,
            "command": "annotate",
            "random_weights": True,
            "cameras": [{"camera": "/zed", "annotations": "/otas"}],
            "weights_seed": 7,
        }
    )
    metadata = written.to_metadata()
    assert all(isinstance(v, str) for v in metadata.values())
    assert metadata["command"] == "annotate" and json.loads(metadata["cameras"])[0]["camera"] == "/zed"
    read = read_provenance(_write(tmp_path / "run.otas.mcap", metadata))
    assert dict(read) == dict(written) and read.source == tmp_path / "run.otas.mcap"
    assert read.version == PROVENANCE_VERSION and read.command == "annotate" and read.random_weights


def test_an_older_record_without_a_version_reads_as_version_0(tmp_path):
    read = read_provenance(_write(tmp_path / "old.otas.mcap", {"command": "annotate"}))
    assert read.version == 0 and read.random_weights is False and "cameras" not in read


def test_a_newer_record_is_refused_by_name(tmp_path):
    path = _write(tmp_path / "new.otas.mcap", {"provenance_version": str(PROVENANCE_VERSION + 1)})
    with pytest.raises(
        InputLogError, match=rf"^{path}: provenance version {PROVENANCE_VERSION + 1} is newer"
    ):
        read_provenance(path)


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("command", "[1, 2]", "provenance 'command' must be text, got list"),
        ("language_model", "12", "provenance 'language_model' must be text, got int"),
        ("random_weights", '"yes"', "provenance 'random_weights' must be true or false, got str"),
        ("provenance_version", "-1", "provenance 'provenance_version' must be a count, got int"),
    ],
)
def test_a_value_of_the_wrong_type_is_one_line_naming_the_key(tmp_path, key, value, expected):
    path = _write(tmp_path / "bad.otas.mcap", {key: value})
    with pytest.raises(InputLogError) as info:
        read_provenance(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {expected}") and "\n" not in message


def test_with_fields_leaves_the_record_as_it_was():
    base = Provenance({"command": "map"})
    more = base.with_fields(map={"voxels": 3})
    assert "map" not in base and more["map"] == {"voxels": 3} and more.command == "map"
    with pytest.raises(TypeError):
        base.record["command"] = "query"  # type: ignore[index]  # a copy is held, read-only


def test_a_nested_record_is_written_as_json():
    source = Provenance({"command": "annotate", "weights": "random"})
    derived = Provenance({"command": "prompt", "source_provenance": source})
    assert json.loads(derived.to_metadata()["source_provenance"]) == {
        "command": "annotate",
        "weights": "random",
    }
    assert derived.as_dict()["source_provenance"]["weights"] == "random"


def test_a_file_without_the_record_is_not_an_otas_output(tmp_path):
    stream = io.BytesIO()
    writer = Writer(stream)
    writer.start()
    writer.finish()
    path = tmp_path / "plain.mcap"
    path.write_bytes(stream.getvalue())
    with pytest.raises(InputLogError, match="not an otas-logs annotated MCAP"):
        read_provenance(path)
