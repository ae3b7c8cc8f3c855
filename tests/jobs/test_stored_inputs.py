"""Our own outputs read back are inputs: a damaged annotated log or map (copied half-way, edited by
another tool, crafted) is one line naming the file, the topic or key, and what is wrong; never an
internal error, never a huge allocation. Before: 45 of 106 such cases ended in internal errors."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from otas_logs.cli import main
from otas_logs.formats.annotated import TOKENS_TOPIC, TOKENS_TYPE
from otas_logs.formats.voxel_map import VOXELS_TOPIC, VOXELS_TYPE
from otas_logs.sources.mcap_chunks import require_summary
from tests._stored import edit_fields, edit_provenance, replace_bytes, rewrite_mcap
from tests.jobs._mcap import RANDOM


def _one_line(argv, capsys, code=1) -> str:
    capsys.readouterr()
    assert main(argv) == code
    lines = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in lines if line.startswith("error:")]
    assert len(errors) == 1 and "internal error" not in errors[0], lines
    return errors[0]


def _cdr_labels_length_at(frame_id: str) -> int:
    """Offset of the labels sequence length in a TokenClusters CDR message: encapsulation, stamp,
    frame_id (length, bytes, NUL, padded to 4), five uint32."""
    text = 4 + len(frame_id) + 1
    return 4 + 8 + text + (-text % 4) + 5 * 4


def _lying_length(data: bytes) -> bytes:
    at = _cdr_labels_length_at("camera_color_optical_frame")
    assert struct.unpack_from("<I", data, at)[0] == 64  # the 8 x 8 labels
    return data[:at] + struct.pack("<I", 0x7FFFFFFF) + data[at + 4 :]


TOKEN_CASES = {
    "labels of the wrong length": (
        edit_fields(TOKENS_TOPIC, TOKENS_TYPE, labels=np.zeros(63, np.uint8)),
        "63 labels for a 8x8 grid",
    ),
    "pooled of the wrong length": (
        edit_fields(TOKENS_TOPIC, TOKENS_TYPE, pooled=np.zeros(255, np.float32)),
        "255 pooled values for",
    ),
    "grid size 0": (edit_fields(TOKENS_TOPIC, TOKENS_TYPE, grid_size=0), "grid_size 0 is not in 1..256"),
    "cluster count 0": (edit_fields(TOKENS_TOPIC, TOKENS_TYPE, clusters=0), "clusters 0 is not in 1..255"),
    "label ids past k": (
        edit_fields(TOKENS_TOPIC, TOKENS_TYPE, labels=np.full(64, 250, np.uint8)),
        "cluster label 250 where there are",
    ),
    "an image size that lies": (
        edit_fields(TOKENS_TOPIC, TOKENS_TYPE, image_width=2**31, image_height=2**31),
        "image size 2147483648x2147483648 is over 67108864 pixels",
    ),
    "an empty image": (edit_fields(TOKENS_TOPIC, TOKENS_TYPE, image_width=0), "image size 0x48 is empty"),
    "pooled NaN": (
        edit_fields(TOKENS_TOPIC, TOKENS_TYPE, pooled=np.full(24 * 512, np.nan, np.float32)),
        "pooled vectors that are not finite",
    ),
    "a CDR length that lies": (replace_bytes(TOKENS_TOPIC, _lying_length), f"not a {TOKENS_TYPE} message"),
    "truncated CDR": (replace_bytes(TOKENS_TOPIC, lambda d: d[:60]), f"not a {TOKENS_TYPE} message"),
    "empty CDR": (replace_bytes(TOKENS_TOPIC, lambda d: b""), f"not a {TOKENS_TYPE} message"),
    "garbage CDR": (
        replace_bytes(TOKENS_TOPIC, lambda d: b"\x00\x01\x00\x00" + bytes(range(256)) * 3),
        f"not a {TOKENS_TYPE} message",
    ),
}


@pytest.mark.parametrize("case", TOKEN_CASES)
def test_prompt_on_damaged_tokens_is_one_line(stored, tmp_path, capsys, case):
    edit, message = TOKEN_CASES[case]
    damaged = rewrite_mcap(stored[0], tmp_path / "damaged.mcap", messages=edit)
    line = _one_line(
        ["prompt", str(damaged), "-o", str(tmp_path / "out.mcap"), *RANDOM, "--prompt", "x"], capsys
    )
    assert line.startswith(f"error: {damaged}: {TOKENS_TOPIC} at log time "), line
    assert message in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["damaged.mcap"]  # nothing written


DEEP_JSON = "[" * 5000 + "]" * 5000
PROVENANCE_CASES = {
    "deeply nested JSON": (
        {"reader_topics": DEEP_JSON},
        "provenance 'reader_topics': nested more than 32 levels deep",
    ),
    "reader_topics a list": ({"reader_topics": ["/a"]}, "provenance 'reader_topics' must map roles to topic"),
    "reader_topics a string": ({"reader_topics": "/camera"}, "provenance 'reader_topics' must map roles"),
    "reader_topics of numbers": ({"reader_topics": {"rgb": 5}}, "provenance 'reader_topics' must map roles"),
    "cameras a string": ({"cameras": '"/camera"'}, "provenance 'cameras' must list 1 to 64 cameras"),
    "cameras empty": ({"cameras": "[]"}, "provenance 'cameras' must list 1 to 64 cameras"),
    "a camera without its prefix": (
        {"cameras": '[{"camera": "/camera"}]'},
        "provenance 'cameras'[0] must name its camera and annotations",
    ),
    "a camera prefix outside /otas": (
        {"cameras": '[{"camera": "/camera", "annotations": "/camera/color"}]'},
        "provenance 'cameras'[0]: annotations '/camera/color' is not /otas or /otas/<camera>",
    ),
    "a camera's topics of numbers": (
        {"cameras": '[{"camera": "/camera", "annotations": "/otas", "rgb": 5}]'},
        "provenance 'cameras'[0] must map roles to topic names",
    ),
    "two cameras on one prefix": (
        {"cameras": json.dumps([{"camera": c, "annotations": "/otas/a"} for c in ("/a", "/b")])},
        "provenance 'cameras' repeats a camera annotations prefix",
    ),
    "preset_config a string": (
        {"preset_config": "small"},
        "provenance 'preset_config' must be a preset table",
    ),
    "preset_config a list": ({"preset_config": [1, 2]}, "provenance 'preset_config' must be a preset table"),
    "preset_config deep": (
        {"preset_config": '{"x": ' + "[" * 40 + "]" * 40 + "}"},
        "nested more than 32 levels deep",
    ),
}


@pytest.mark.parametrize("case", PROVENANCE_CASES)
def test_prompt_on_damaged_provenance_is_one_line(stored, tmp_path, capsys, case):
    values, message = PROVENANCE_CASES[case]
    damaged = rewrite_mcap(stored[0], tmp_path / "damaged.mcap", metadata=edit_provenance(**values))
    line = _one_line(
        ["prompt", str(damaged), "-o", str(tmp_path / "out.mcap"), *RANDOM, "--prompt", "x"], capsys
    )
    assert line.startswith(f"error: {damaged}: "), line
    assert message in line, line


def test_a_provenance_without_reader_topics_still_reprompts(stored, tmp_path, capsys):
    # null is what older files hold: the colour topic is then unknown, the tokens still answer
    damaged = rewrite_mcap(stored[0], tmp_path / "old.mcap", metadata=edit_provenance(reader_topics="null"))
    assert main(["prompt", str(damaged), "-o", str(tmp_path / "out.mcap"), *RANDOM, "--prompt", "x"]) == 0


def _voxels(**fields):
    return edit_fields(VOXELS_TOPIC, VOXELS_TYPE, **fields)


def _points(stored_map, value):
    """The map's voxel points all set to ``value``."""
    from tests.jobs._mcap import decoded

    (msg,) = [m for *_, m in decoded(stored_map, [VOXELS_TOPIC])]
    return np.full(len(msg.centers), value, np.float32)


MAP_CASES = {
    "NaN points": (lambda m: _voxels(centers=_points(m, np.nan)), "voxel points that are not finite"),
    "infinite points": (lambda m: _voxels(centers=_points(m, np.inf)), "voxel points that are not finite"),
    "points far from the origin": (
        lambda m: _voxels(centers=_points(m, 1e12)),
        "voxel size 0.5 m: points beyond",
    ),
    "voxel size 0": (lambda m: _voxels(voxel_size_m=0.0), "voxel size 0.0 m is not a positive finite size"),
    "voxel size NaN": (lambda m: _voxels(voxel_size_m=float("nan")), "voxel size nan m is not a positive"),
    "negative voxel size": (lambda m: _voxels(voxel_size_m=-0.5), "voxel size -0.5 m is not a positive"),
    "tiny voxel size": (lambda m: _voxels(voxel_size_m=1e-30), "points beyond +-1048576 voxels"),
    "garbage CDR": (lambda m: replace_bytes(VOXELS_TOPIC, lambda d: d[:30]), f"not a {VOXELS_TYPE} message"),
}


@pytest.mark.parametrize("case", MAP_CASES)
def test_query_on_a_damaged_map_is_one_line(stored, tmp_path, capsys, case):
    make_edit, message = MAP_CASES[case]
    damaged = rewrite_mcap(stored[1], tmp_path / "damaged.mcap", messages=make_edit(stored[1]))
    line = _one_line(
        ["query", str(damaged), "-o", str(tmp_path / "q.mcap"), *RANDOM, "--prompt", "x"], capsys
    )
    assert line.startswith(f"error: {damaged}: {VOXELS_TOPIC}: "), line
    assert message in line, line


@pytest.mark.parametrize("origin", [[float("nan"), 0, 0], [0, 0], "x", [True, 0, 0]])
def test_query_on_a_map_whose_grid_origin_is_damaged_is_one_line(stored, tmp_path, capsys, origin):
    from tests.jobs._mcap import metadata

    record = metadata(stored[1])["otas_provenance"]
    import json

    stored_map = json.loads(record["map"])
    stored_map["voxel_origin_m"] = origin
    damaged = rewrite_mcap(stored[1], tmp_path / "damaged.mcap", metadata=edit_provenance(map=stored_map))
    line = _one_line(["query", str(damaged), *RANDOM, "--prompt", "x"], capsys)
    assert line.startswith(f"error: {damaged}: "), line
    assert "voxel_origin_m" in line or "grid origin" in line, line


def test_a_log_made_before_cameras_were_recorded_reprompts_its_one_camera(stored, tmp_path):
    # no 'cameras' key: one camera, the plain /otas/ topics, its colour from 'reader_topics'
    old = rewrite_mcap(stored[0], tmp_path / "old.mcap", metadata=edit_provenance(cameras=None))
    out = tmp_path / "out.mcap"
    assert main(["prompt", str(old), "-o", str(out), *RANDOM, "--prompt", "x"]) == 0
    assert "/otas/x/mask" in {c.topic for c in require_summary(out).channels.values()}


def test_a_provenance_that_does_not_describe_the_log_is_one_line(stored, tmp_path, capsys):
    """Tokens of no camera the provenance names, or a camera whose tokens the log lacks: one line,
    never a camera skipped unsaid."""
    args = [*RANDOM, "--prompt", "x", "-o", str(tmp_path / "out.mcap")]
    elsewhere = json.dumps([{"camera": "/camera", "annotations": "/otas/front"}])
    moved = rewrite_mcap(stored[0], tmp_path / "moved.mcap", metadata=edit_provenance(cameras=elsewhere))
    line = _one_line(["prompt", str(moved), *args], capsys)
    assert line.startswith(f"error: {moved}: /otas/tokens holds tokens of no camera its provenance names")
    without = rewrite_mcap(stored[0], tmp_path / "without.mcap", drop=TOKENS_TOPIC)
    line = _one_line(["prompt", str(without), *args], capsys)
    assert line.endswith("with tokens /otas/tokens, which the log does not have"), line
    assert not (tmp_path / "out.mcap").exists()


def test_an_annotated_log_opens_with_its_provenance_cameras_and_channels(annotated, sample_bag, tmp_path):
    from otas_logs.errors import InputLogError, InputNotFoundError
    from otas_logs.formats.annotated_log import AnnotatedLog, CopyFeed

    log = AnnotatedLog.open(annotated[0])
    assert log.provenance.command == "annotate" and log.provenance.source == annotated[0]
    assert [(c.name, c.prefix) for c in log.cameras] == [("/camera", "/otas")]
    assert TOKENS_TOPIC in log.topics and "/camera/color/image_raw" in log.topics
    frames = log.message_count(TOKENS_TOPIC)
    assert frames == 12  # the sample's frames, one token message each
    source = log.reader(lambda _topic: False)  # copies nothing
    assert source.channels == dict(log.channels) and not source.kept
    batches = source.token_batches(CopyFeed(), log.cameras, 1, (log.provenance["language_model"], 512))
    first = next(iter(batches))[0]
    assert first.alignment.pooled.shape[1] == 512 and first.camera == "/camera"
    with pytest.raises(InputNotFoundError, match=r"missing\.otas\.mcap: log not found"):
        AnnotatedLog.open(tmp_path / "missing.otas.mcap")
    with pytest.raises(InputLogError, match="not an otas-logs annotated MCAP"):
        AnnotatedLog.open(sample_bag)
