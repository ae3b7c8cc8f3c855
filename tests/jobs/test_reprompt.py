"""`otas-logs prompt`: new prompts from the stored tokens, the input's chunks copied whole."""

from __future__ import annotations

import json

from otas_logs.cli import main
from tests._stored import rewrite_mcap
from tests.jobs._mcap import CAMERA, RANDOM, decoded, header_ns, metadata, raw


def test_reprompting_with_new_prompts_replaces_the_old_masks(annotated, tmp_path):
    out, _ = annotated
    new = tmp_path / "puddle.mcap"
    assert (
        main(["prompt", str(out), "-o", str(new), *RANDOM, "--prompt", "puddle", "--negative", "road"]) == 0
    )
    topics = {t for t, *_ in raw(new)}
    assert (
        "/otas/puddle/mask" in topics and "/otas/gravel_road/mask" not in topics and "/otas/tokens" in topics
    )


def test_refined_reprompting_matches_refined_annotation(sample_bag, tmp_path):
    """With SAM 2.1 (random Hiera-T): prompt re-encodes the frames and refines exactly as annotate."""
    w = ["--weights", "random", "--device", "cpu"]
    out, again, slim = tmp_path / "r.mcap", tmp_path / "rp.mcap", tmp_path / "slim.mcap"
    common = ["--prompt", "road", "--negative", "sky"]
    assert main(["annotate", str(sample_bag), "-o", str(out), *w, *common, "--max-frames", "2"]) == 0
    assert main(["prompt", str(out), "-o", str(again), *w, *common]) == 0
    first = {header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(out, ["/otas/road/mask"])}
    second = {header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(again, ["/otas/road/mask"])}
    assert len(first) == 2 and first == second
    assert (
        json.loads(metadata(again)["otas_provenance"]["preset_config"])["refine"]["refiner"]
        == "sam2.1_hiera_t"
    )
    assert main(["prompt", str(out), "-o", str(slim), *RANDOM, *common, "--no-passthrough"]) == 0
    assert {t for t, *_ in raw(slim)} == {
        CAMERA,
        "/camera/color/camera_info",
        "/otas/tokens",
        "/otas/road/mask",
        "/otas/road/similarity",
        "/otas/overlay/compressed",
    }


def _chunk_topics(path):
    """[(topics in the chunk, compressed bytes)] in file order."""
    from otas_logs.sources.mcap_chunks import iter_chunks, read_summary

    channels = read_summary(path).channels
    return [
        (frozenset(channels[i].topic for i in chunk.channel_ids), bytes(chunk.chunk.data))
        for chunk in iter_chunks(path)
    ]


def _lane(topics):
    if topics == {"/otas/tokens"}:
        return "tokens"
    if all(t.startswith("/otas/") for t in topics):
        return "annotations"
    assert not any(t.startswith("/otas/") for t in topics), topics
    return "input"


def test_annotate_keeps_input_annotations_and_tokens_in_separate_chunks(annotated):
    out, _ = annotated
    lanes = [_lane(topics) for topics, _ in _chunk_topics(out)]  # fails on a mixed chunk
    assert lanes.count("tokens") == 12 and lanes.count("annotations") == 12


def test_reprompting_copies_the_input_chunks_whole_and_drops_the_old_ones(annotated, tmp_path):
    from collections import Counter

    out, _ = annotated
    new = tmp_path / "puddle.mcap"
    assert main(["prompt", str(out), "-o", str(new), *RANDOM, "--prompt", "puddle"]) == 0
    before, after = _chunk_topics(out), _chunk_topics(new)
    kept = [data for topics, data in before if _lane(topics) != "annotations"]
    written = {data for _, data in after}
    assert all(data in written for data in kept)  # verbatim: the same compressed bytes
    assert not any("/otas/gravel_road/mask" in topics for topics, _ in after)
    assert sum("/otas/puddle/mask" in topics for topics, _ in after) == 12
    old = Counter(row for row in raw(out) if not row[0].startswith("/otas/") or row[0] == "/otas/tokens")
    copied = Counter(row for row in raw(new) if not row[0].startswith("/otas/") or row[0] == "/otas/tokens")
    assert copied == old  # every kept message once, bytes and times equal


def test_logs_with_mixed_chunks_are_reprompted_the_same(annotated, tmp_path):
    """Logs whose chunks mix topics (other writers, older otas-logs) are split, not copied."""
    out, _ = annotated
    mixed = tmp_path / "mixed.mcap"
    rewrite_mcap(out, mixed, chunk_size=256 * 1024)  # mcap's writer: channel records inside chunks
    assert any(_lane_mixed(topics) for topics, _ in _chunk_topics(mixed))
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for source, target in ((out, a), (mixed, b)):
        assert main(["prompt", str(source), "-o", str(target), *RANDOM, "--prompt", "puddle"]) == 0
    masks = [
        {header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(p, ["/otas/puddle/mask"])}
        for p in (a, b)
    ]
    assert len(masks[0]) == 12 and masks[0] == masks[1]
    keep = lambda row: not row[0].startswith("/otas/") or row[0] == "/otas/tokens"  # noqa: E731
    assert sorted(filter(keep, raw(a))) == sorted(filter(keep, raw(b)))


def _lane_mixed(topics):
    return any(t.startswith("/otas/") for t in topics) and not all(t.startswith("/otas/") for t in topics)


def test_an_incomplete_annotated_log_is_refused_with_one_line(annotated, tmp_path, capsys):
    out, _ = annotated
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    assert main(["prompt", str(cut), "-o", str(tmp_path / "x.mcap"), *RANDOM, "--prompt", "road"]) != 0
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(cut) in err and "no summary section" in err
    assert not (tmp_path / "x.mcap").exists()


def test_prompt_takes_the_random_weights_the_log_was_annotated_with(annotated, tmp_path, capsys):
    """No --weights: the input's (seeded random here), not the hub's."""
    out, _ = annotated
    new = tmp_path / "same_weights.mcap"
    assert main(["prompt", str(out), "-o", str(new), "--device", "cpu", "--prompt", "puddle"]) == 0
    assert "seeded random weights" in capsys.readouterr().err
    provenance = metadata(new)["otas_provenance"]
    assert provenance["weights"] == "random" and json.loads(provenance["random_weights"]) is True


def test_prompt_needs_the_checkpoint_folder_that_made_the_log_and_checks_it(sample_bag, tmp_path, capsys):
    """A log says which checkpoint files made it, never where to load them from: --weights DIR."""
    import hashlib

    from tests.models._checkpoints import write_original_checkpoints

    folder = write_original_checkpoints(tmp_path / "weights", seed=21)
    annotated = tmp_path / "dir.otas.mcap"
    common = ["--device", "cpu", "--no-refine", "--prompt", "road"]
    annotate = [
        "annotate",
        str(sample_bag),
        "-o",
        str(annotated),
        "--weights",
        str(folder),
        "--max-frames",
        "2",
    ]
    assert main([*annotate, *common]) == 0
    capsys.readouterr()
    assert main(["prompt", str(annotated), "-o", str(tmp_path / "w.mcap"), *common]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    digest = hashlib.sha256((folder / "ViT-B-16.pt").read_bytes()).hexdigest()
    assert err.startswith(f"error: {annotated}: was made with a folder of checkpoints")
    assert f"--weights DIR with ViT-B-16.pt (SHA-256 {digest[:12]}...)" in err
    again = tmp_path / "again.mcap"
    assert main(["prompt", str(annotated), "-o", str(again), "--weights", str(folder), *common]) == 0
    first = {header_ns(m.header): bytes(m.data) for *_, m in decoded(annotated, ["/otas/road/mask"])}
    second = {header_ns(m.header): bytes(m.data) for *_, m in decoded(again, ["/otas/road/mask"])}
    assert first == second and metadata(again)["otas_provenance"]["weights"] == f"dir:{folder}"
    capsys.readouterr()
    with open(folder / "ViT-B-16.pt", "ab") as changed:  # not the file that made it any more
        changed.write(b"\0")
    assert (
        main(["prompt", str(annotated), "-o", str(tmp_path / "x.mcap"), "--weights", str(folder), *common])
        == 1
    )
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"error: {annotated}: was made with ViT-B-16.pt of SHA-256 {digest[:12]}...")
    assert "--weights" in err


CLASSES = (
    '[[class]]\nname = "puddle"\nprompts = ["puddle"]\n'
    '[[class]]\nname = "grass"\nprompts = ["grass"]\ncolor = [0, 200, 0]\n'
)


def _rrd_segmentations(rrd):
    """{stamp ns: (H, W) class ids} of ``world/camera/image/segmentation``, and the coverage series' names."""
    import numpy as np
    import pyarrow as pa
    import rerun as rr

    reader = rr.chunk.RrdReader(str(rrd))
    assert len(reader.blueprints()) == 1 and len(reader.recordings()) == 1
    segmentations, series = {}, set()
    for chunk in reader.stream(store=reader.recordings()[0]).to_chunks():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/world/camera/image/segmentation":
            stamps = batch.column("stamp").cast(pa.int64()).to_pylist()
            formats = batch.column("SegmentationImage:format").to_pylist()
            buffers = batch.column("SegmentationImage:buffer").to_pylist()
            for stamp, fmt, buf in zip(stamps, formats, buffers, strict=True):
                assert stamp not in segmentations  # one per frame
                shape = (fmt[0]["height"], fmt[0]["width"])
                segmentations[stamp] = np.asarray(buf[0], np.uint8).reshape(shape)
        if "SeriesLines:names" in batch.schema.names:
            series.update(batch.column("SeriesLines:names").to_pylist()[-1])
    return segmentations, series


def _labels(path):
    import numpy as np

    return {
        header_ns(msg.header): np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width)
        for *_, msg in decoded(path, ["/otas/labels"])
    }


def _verify(rrd):
    import subprocess
    import sys
    from pathlib import Path

    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr


def test_prompt_rrd_records_the_new_classes_as_annotate_does(annotated, tmp_path, capsys):
    import numpy as np

    out, annotate_rrd = annotated
    classes = tmp_path / "classes.toml"
    classes.write_text(CLASSES)
    new, rrd = tmp_path / "new.mcap", tmp_path / "new.rrd"
    args = ["prompt", str(out), "-o", str(new), "--rrd", str(rrd), *RANDOM, "--classes", str(classes)]
    assert main(args) == 0
    assert "12 of 12 frames with their camera frame" in capsys.readouterr().out
    _verify(rrd)
    segmentations, series = _rrd_segmentations(rrd)
    labels = _labels(new)
    assert len(labels) == 12 and sorted(segmentations) == sorted(labels)
    for stamp, ids in labels.items():
        np.testing.assert_array_equal(segmentations[stamp], ids)
    assert series == {"puddle", "grass"}
    # the same entities as annotate's recording, the camera ones included (depth, pose, points)
    import rerun as rr

    def entities(path):
        return {c.entity_path for c in rr.chunk.RrdReader(str(path)).stream().to_chunks()}

    expected = {e.replace("gravel_road", "puddle") for e in entities(annotate_rrd)}
    assert expected <= entities(rrd)
    assert {"/world/camera", "/world/camera/image/depth", "/world/camera/points", "/world/trajectory"} <= (
        entities(rrd)
    )
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_prompt_rrd_of_a_log_without_depth_or_tf_still_records_every_frame(annotated, tmp_path):
    """A --no-passthrough output keeps only the colour image, its camera info and the tokens."""
    out, _ = annotated
    slim, again, rrd = tmp_path / "slim.mcap", tmp_path / "again.mcap", tmp_path / "again.rrd"
    assert main(["prompt", str(out), "-o", str(slim), *RANDOM, "--prompt", "road", "--no-passthrough"]) == 0
    assert (
        main(["prompt", str(slim), "-o", str(again), "--rrd", str(rrd), *RANDOM, "--prompt", "puddle"]) == 0
    )
    _verify(rrd)
    segmentations, series = _rrd_segmentations(rrd)
    masks = {header_ns(m.header): bytes(m.data) for *_, m in decoded(again, ["/otas/puddle/mask"])}
    assert len(segmentations) == len(masks) == 12 and series == {"puddle"}
    for stamp, ids in segmentations.items():
        assert ((ids == 1).astype("uint8") * 255).tobytes() == masks[stamp]


def test_prompt_refuses_an_rrd_that_is_the_output_or_the_input(annotated, tmp_path, capsys):
    out, _ = annotated
    new = tmp_path / "x.mcap"
    for rrd, says in ((new, "must name different files"), (out, "would overwrite the input log")):
        capsys.readouterr()
        assert main(["prompt", str(out), "-o", str(new), "--rrd", str(rrd), *RANDOM, "--prompt", "road"]) != 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
    assert not new.exists()


def test_a_failed_recording_leaves_no_rrd_and_no_mcap(annotated, tmp_path, monkeypatch, capsys):
    from otas_logs.sinks.rerun_recording import RerunRecording

    def fail(*_args):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(RerunRecording, "log_frame", fail)
    out, _ = annotated
    new, rrd = tmp_path / "x.mcap", tmp_path / "x.rrd"
    assert main(["prompt", str(out), "-o", str(new), "--rrd", str(rrd), *RANDOM, "--prompt", "road"]) != 0
    assert "disk on fire" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_prompt_rrd_of_a_log_without_camera_info_is_one_line_and_writes_nothing(annotated, tmp_path, capsys):
    out, _ = annotated
    blind = tmp_path / "blind.mcap"
    rewrite_mcap(out, blind, drop="/camera/color/camera_info")
    new, rrd = tmp_path / "x.mcap", tmp_path / "x.rrd"
    capsys.readouterr()
    assert main(["prompt", str(blind), "-o", str(new), "--rrd", str(rrd), *RANDOM, "--prompt", "road"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"error: {blind}: --rrd needs the camera topic '/camera/color/camera_info'"), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blind.mcap"]
    assert main(["prompt", str(blind), "-o", str(new), *RANDOM, "--prompt", "road"]) == 0  # no frames read
