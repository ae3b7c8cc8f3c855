"""`otas-logs annotate` and `otas-logs prompt` end to end on the sample bag."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from otas_logs.cli import main
from otas_logs.ros.msgdef import split_message_definition
from tests.jobs._mcap import CAMERA, RANDOM, decoded, header_ns, metadata, raw

SIMILARITY_ATOL = 1e-5  # prompt against annotate, normalised scores (docs/annotate.md)


def test_annotation_topics_follow_the_input_frames(sample_bag, annotated):
    out, _ = annotated
    inputs = {
        header_ns(msg.header): (m.log_time, msg.header.frame_id)
        for _, _, m, msg in decoded(sample_bag, [CAMERA])
    }
    topics = [
        "/otas/gravel_road/mask",
        "/otas/gravel_road/similarity",
        "/otas/overlay/compressed",
        "/otas/tokens",
    ]
    by_topic = {t: [] for t in topics}
    for _, channel, message, msg in decoded(out, topics):
        by_topic[channel.topic].append((header_ns(msg.header), message.log_time, msg.header.frame_id, msg))
    for topic, rows in by_topic.items():
        assert len(rows) == len(inputs) == 12, topic
        for stamp, log_time, frame_id, _ in rows:
            assert inputs[stamp] == (log_time, frame_id), topic
    mask = by_topic["/otas/gravel_road/mask"][0][3]
    assert (mask.encoding, mask.height, mask.width) == ("mono8", 120, 160)
    assert set(np.unique(np.frombuffer(mask.data, np.uint8))) <= {0, 255}
    sim = by_topic["/otas/gravel_road/similarity"][0][3]
    values = np.frombuffer(sim.data, np.float32)
    assert sim.encoding == "32FC1" and values.size == 160 * 120 and 0 <= values.min() <= values.max() <= 1
    tokens = by_topic["/otas/tokens"][0][3]
    assert (tokens.grid_size, tokens.clusters, tokens.embed_dim) == (16, 24, 512)
    assert len(tokens.labels) == 256 and len(tokens.pooled) == 24 * 512
    assert (tokens.image_width, tokens.image_height) == (160, 120)


def test_passthrough_is_byte_identical_per_message(sample_bag, annotated):
    from collections import Counter

    out, _ = annotated
    written = raw(out)
    copied = Counter(row for row in written if not row[0].startswith("/otas/"))
    assert copied == Counter(raw(sample_bag))  # every input message exactly once, bytes and times equal
    with open(out, "rb") as stream:  # and the file itself is in log-time order
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]
    assert times == sorted(times)
    with open(sample_bag, "rb") as a, open(out, "rb") as b:
        src = make_reader(a).get_summary()
        dst = make_reader(b).get_summary()
    schemas_out = {(s.name, s.data) for s in dst.schemas.values()}
    assert {(s.name, s.data) for s in src.schemas.values()} <= schemas_out
    assert {c.topic for c in src.channels.values()} <= {c.topic for c in dst.channels.values()}
    assert "ground_truth/scene.json" in {a.name for a in make_reader(open(out, "rb")).iter_attachments()}


def test_rosbags_decodes_every_output_topic_from_the_schema_texts_alone(annotated):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    out, _ = annotated
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        store = get_typestore(Stores.EMPTY)
        for schema in summary.schemas.values():
            root, deps = split_message_definition(schema.data.decode())
            types = get_types_from_msg(root, schema.name)
            for name, text in deps.items():
                types.update(
                    get_types_from_msg(text, name if "/msg/" in name else name.replace("/", "/msg/"))
                )
            store.register(types)
        counts = {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic.startswith("/otas/"):
                msg = store.deserialize_cdr(message.data, schema.name)
                assert header_ns(msg.header) > 0
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == dict.fromkeys(
        [
            "/otas/gravel_road/mask",
            "/otas/gravel_road/similarity",
            "/otas/overlay/compressed",
            "/otas/tokens",
        ],
        12,
    )


def test_rerun_reads_the_mcap_image_topics(annotated):
    import rerun as rr

    out, _ = annotated
    components = {}
    for chunk in rr.chunk.McapReader(str(out)).stream().to_chunks():
        components.setdefault(chunk.entity_path, set()).update(f.name for f in chunk.to_record_batch().schema)
    assert "EncodedImage:blob" in components["/otas/overlay/compressed"]
    assert components["/otas/gravel_road/mask"] & {"Image:buffer", "DepthImage:buffer"}


def test_the_recording_verifies_and_has_the_camera_entities(annotated):
    import rerun as rr

    _, rrd = annotated
    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    timelines = {}
    for chunk in rr.chunk.RrdReader(str(rrd)).stream().to_chunks():
        timelines.setdefault(chunk.entity_path, set()).update(chunk.timeline_names)
    for entity in (
        "/world/camera",
        "/world/camera/image/rgb",
        "/world/camera/image/depth",
        "/world/camera/image/segmentation",
        "/similarity/gravel_road",
        "/coverage/gravel_road",
    ):
        assert timelines[entity] == {"stamp", "frame"}, entity  # log time only, no wall clock
    assert "/otas/provenance" in timelines


def test_provenancemetadata(annotated, sample_bag):
    out, _ = annotated
    meta = metadata(out)["otas_provenance"]
    assert meta["random_weights"] == "true" and "not segmentation results" in meta["warning"]
    assert meta["preset"] == "small" and meta["input_file"] == sample_bag.name
    assert json.loads(meta["prompts"])["classes"][0]["positive"] == ["gravel road"]
    assert meta["vision_model"].startswith("timm/") and meta["weights"] == "random"
    assert json.loads(meta["input_summary"])["format"] == "mcap"


def test_no_passthrough_writes_only_the_camera_stream_and_annotations(sample_bag, tmp_path):
    out = tmp_path / "slim.mcap"
    assert (
        main(["annotate", str(sample_bag), "-o", str(out), *RANDOM, "--prompt", "road", "--no-passthrough"])
        == 0
    )
    topics = {t for t, *_ in raw(out)}
    assert topics == {
        CAMERA,
        "/camera/color/camera_info",
        "/otas/road/mask",
        "/otas/road/similarity",
        "/otas/overlay/compressed",
        "/otas/tokens",
    }


def test_multi_class_from_a_classes_file_and_reprompting_matches(sample_bag, tmp_path):
    classes = tmp_path / "classes.toml"
    classes.write_text(
        'negatives = ["sky"]\n[[class]]\nname = "road"\nprompts = ["road", "gravel"]\nnegatives = ["grass"]\n'
        '[[class]]\nname = "tree"\nprompts = ["tree"]\nthreshold = 0.6\ncolor = [0, 200, 0]\n'
    )
    out, again = tmp_path / "multi.mcap", tmp_path / "again.mcap"
    assert main(["annotate", str(sample_bag), "-o", str(out), *RANDOM, "--classes", str(classes)]) == 0
    assert main(["prompt", str(out), "-o", str(again), *RANDOM, "--classes", str(classes)]) == 0
    first = {
        (c.topic, header_ns(msg.header)): bytes(msg.data)
        for _, c, _, msg in decoded(out)
        if "/otas/" in c.topic and c.topic != "/otas/tokens"
    }
    second = {
        (c.topic, header_ns(msg.header)): bytes(msg.data)
        for _, c, _, msg in decoded(again)
        if "/otas/" in c.topic and c.topic != "/otas/tokens"
    }
    labels = [k for k in first if k[0] == "/otas/labels"]
    assert len(labels) == 12 and set(np.unique(np.frombuffer(first[labels[0]], np.uint8))) <= {0, 1, 2}
    # what docs/annotate.md promises: the same masks and labels, similarity maps within 1e-5 (the
    # text encoder and the products run with other thread counts, so kernels round differently)
    for key, data in first.items():
        if key[0].endswith("/similarity"):
            ours, again_ = (np.frombuffer(b, np.float32) for b in (data, second[key]))
            assert ours.shape == again_.shape and np.abs(ours - again_).max() <= SIMILARITY_ATOL, key
        elif key[0] != "/otas/overlay/compressed":  # JPEG bytes may differ by encoder state
            assert second[key] == data, key
    assert metadata(again)["otas_provenance"]["command"] == "prompt"


def test_an_interrupted_run_leaves_nothing(sample_bag, tmp_path, monkeypatch):
    from otas_logs.stages import pipeline

    calls = {"n": 0}
    original = pipeline.Otas2D.run

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(pipeline.Otas2D, "run", failing)
    out, rrd = tmp_path / "x.mcap", tmp_path / "x.rrd"
    code = main(
        [
            "annotate",
            str(sample_bag),
            "-o",
            str(out),
            "--rrd",
            str(rrd),
            *RANDOM,
            "--prompt",
            "road",
            "--batch-size",
            "2",
        ]
    )
    assert code == 130
    assert list(tmp_path.iterdir()) == []


def test_bad_inputs_give_one_line_errors(sample_bag, annotated, tmp_path, capsys):
    out = tmp_path / "o.mcap"
    base = ["annotate", str(sample_bag), "-o", str(out), *RANDOM]
    bad = tmp_path / "bad.toml"
    bad.write_text('[[class]]\nname = "road"\nprompt = ["road"]\n')
    assert main([*base, "--classes", str(tmp_path / "missing.toml")]) == 2
    assert main([*base, "--classes", str(bad)]) == 2
    assert main([*base, "--classes", str(bad), "--prompt", "x"]) == 2
    assert main(["annotate", str(tmp_path / "nope.mcap"), "-o", str(out), *RANDOM]) == 2
    assert main(["annotate", str(annotated[0]), "-o", str(out), *RANDOM, "--prompt", "x"]) == 2
    assert main([*base, "--prompt", "x", "-o", str(sample_bag)]) == 2
    assert main(["prompt", str(sample_bag), "-o", str(out), *RANDOM, "--prompt", "x"]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 7
    assert "missing.toml" in errors[0] and "unknown key 'class[0].prompt'" in errors[1]
    assert "exclude each other" in errors[2] and "nope.mcap" in errors[3]
    assert "otas-logs prompt" in errors[4] and "overwrite the input" in errors[5]
    assert "not an otas-logs annotated MCAP" in errors[6]
    assert not out.exists()


@pytest.mark.parametrize("fixture", ["sample_db3_folder", "sample_ros1_bag"])
def test_ros_bags_are_annotated_with_passthrough(fixture, request, tmp_path):
    bag = request.getfixturevalue(fixture)
    out = tmp_path / "bag.mcap"
    assert main(["annotate", str(bag), "-o", str(out), *RANDOM, "--prompt", "road", "--max-frames", "3"]) == 0
    counts = {}
    for _, channel, _, _ in decoded(out):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/otas/road/mask"] == 3 and counts[CAMERA] == 12 and counts["/tf"] > 12
    again = tmp_path / "again.mcap"  # ROS 1 messages were migrated to ROS 2: prompt must decode them
    assert main(["prompt", str(out), "-o", str(again), *RANDOM, "--prompt", "road"]) == 0
    first = {header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(out, ["/otas/road/mask"])}
    assert first == {
        header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(again, ["/otas/road/mask"])
    }
    overlays = [msg for *_, msg in decoded(again, ["/otas/overlay/compressed"])]
    assert len(overlays) == 3


def test_masks_do_not_depend_on_the_batch_size(sample_bag, tmp_path):
    """k = 4 with batches of 3 in annotate and of 8 in prompt: the same bits."""
    out, again = tmp_path / "k4.mcap", tmp_path / "k4p.mcap"
    k4 = ["--set", "alignment.clusters=4", "--set", "alignment.pca_components=4"]
    assert (
        main(
            [
                "annotate",
                str(sample_bag),
                "-o",
                str(out),
                *RANDOM,
                *k4,
                "--batch-size",
                "3",
                "--prompt",
                "road",
                "--negative",
                "sky",
            ]
        )
        == 0
    )
    assert main(["prompt", str(out), "-o", str(again), *RANDOM, "--prompt", "road", "--negative", "sky"]) == 0
    first = {header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(out, ["/otas/road/mask"])}
    second = {header_ns(msg.header): bytes(msg.data) for *_, msg in decoded(again, ["/otas/road/mask"])}
    assert len(first) == 12 and first == second
    meta = metadata(again)["otas_provenance"]
    assert json.loads(meta["preset_config"])["alignment"]["clusters"] == 4  # the annotating preset was used


def test_oracle_masks_in_the_output_match_the_ground_truth_topic(sample_bag, tmp_path, cpu):
    from otas_logs.config import load_preset
    from otas_logs.jobs.annotate import AnnotateRequest, annotate
    from otas_logs.sample.scene import ROAD
    from otas_logs.stages.prompting import PromptSet
    from tests._bagdata import read_bag
    from tests.stages._oracle import oracle_encoders

    bag = read_bag(sample_bag)
    encoders = oracle_encoders(bag, cpu)
    prompts = PromptSet.single(("road",), ("sky", "grass", "tree", "rock", "water"))
    out = tmp_path / "oracle.mcap"
    report = annotate(AnnotateRequest(sample_bag, out), load_preset("small", refine=False), encoders, prompts)
    assert report.frames == 12
    pred, gt = [], []
    for _, _, _, msg in decoded(out, ["/otas/road/mask"]):
        pred.append(np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width) == 255)
        gt.append(bag.semantic[header_ns(msg.header)] == ROAD)
    pred, gt = np.stack(pred), np.stack(gt)
    iou = np.logical_and(pred, gt).sum() / np.logical_or(pred, gt).sum()
    assert iou >= 0.9, iou


@pytest.mark.parametrize("fixture", ["sample_noetic_bag", "sample_ros1_mcap"])
def test_ros1_logs_annotate_into_a_ros2_mcap_everyone_reads(fixture, request, tmp_path):
    """ROS 1 messages become ROS 2 ones (CameraInfo D K R P -> d k r p, no header seq): otas-logs,
    rosbags and Rerun read the output back."""
    import rerun as rr
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from otas_logs.frames import FrameReader

    log = request.getfixturevalue(fixture)
    out = tmp_path / "ros1.otas.mcap"
    assert main(["annotate", str(log), "-o", str(out), *RANDOM, "--prompt", "road", "--max-frames", "3"]) == 0
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    info = next(s for s in summary.schemas.values() if s.name == "sensor_msgs/msg/CameraInfo")
    assert "float64[9] k" in info.data.decode() and "seq" not in info.data.decode()
    assert len(list(FrameReader(out))) == 12  # otas-logs reads its own output
    with AnyReader([out]) as reader:
        decoded_count = sum(1 for c, _, raw in reader.messages() if reader.deserialize(raw, c.msgtype))
        infos = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.msgtype == "sensor_msgs/msg/CameraInfo"
        ]
    assert decoded_count == sum(summary.statistics.channel_message_counts.values())
    with AnyReader([request.getfixturevalue("sample_bag")]) as reader:  # the recording the log holds
        first = next(
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.msgtype == "sensor_msgs/msg/CameraInfo"
        )
    np.testing.assert_array_equal(infos[0].k, first.k)
    entities = {chunk.entity_path for chunk in rr.chunk.McapReader(str(out)).stream().to_chunks()}
    assert "/otas/road/mask" in entities and "/camera/color/camera_info" in entities


@pytest.mark.parametrize("fixture", ["split_noetic_bags", "split_mcaps"])
def test_a_split_recording_annotates_into_one_mcap(fixture, sample_bag, request, tmp_path):
    """The parts, named in any order, give one output with every input message once, in time
    order, every frame annotated, and the parts named in its provenance."""
    from otas_logs.frames import FrameReader
    from otas_logs.sources import inspect_log

    parts = request.getfixturevalue(fixture)
    out = tmp_path / "run.otas.mcap"
    args = ["annotate", *map(str, reversed(parts)), "-o", str(out), *RANDOM, "--prompt", "road"]
    assert main(args) == 0
    counts = {t.topic: t.count for t in inspect_log(out).topics}
    whole = {t.topic: t.count for t in inspect_log(sample_bag).topics}
    assert {t: counts[t] for t in whole} == whole
    assert counts["/otas/road/mask"] == 12
    with open(out, "rb") as stream:
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]
    assert times == sorted(times)
    assert len(list(FrameReader(out))) == 12
    provenance = metadata(out)["otas_provenance"]
    assert json.loads(provenance["input_parts"]) == [str(p) for p in parts]
    if fixture == "split_mcaps":  # the parts' metadata, each distinct record once
        assert metadata(out)["recorder"] == {"name": "tests split recorder", "robot": "sample"}


def test_an_output_onto_any_part_of_a_split_log_is_refused(split_mcaps, tmp_path, capsys):
    before = split_mcaps[1].read_bytes()
    args = ["annotate", *map(str, split_mcaps), "-o", str(split_mcaps[1]), "--overwrite", *RANDOM]
    assert main(args) == 2
    assert "run_1.mcap: output would overwrite the input log" in capsys.readouterr().err
    assert split_mcaps[1].read_bytes() == before


def test_the_library_shows_nothing_and_tells_the_callers_progress(
    sample_bag, random_encoders, tmp_path, capsys
):
    """Progress reaches the caller through the factory it passes; the library itself prints nothing."""
    import contextlib

    from otas_logs.config import load_preset
    from otas_logs.frames import ReaderOptions
    from otas_logs.jobs.annotate import AnnotateRequest, annotate
    from otas_logs.stages.prompting import PromptSet

    calls: list = []

    @contextlib.contextmanager
    def progress(total, what):
        calls.append((total, what))
        yield lambda: calls.append("frame")

    prompts = PromptSet.single(("road",), ("sky",))
    preset = load_preset("small", ["alignment.grid_size=16"], refine=False)
    args = (AnnotateRequest(sample_bag, tmp_path / "a.mcap"), preset, random_encoders, prompts)
    annotate(*args, ReaderOptions(max_frames=3), progress=progress)
    assert calls == [(3, "annotate"), "frame", "frame", "frame"]
    annotate(AnnotateRequest(sample_bag, tmp_path / "b.mcap"), *args[1:], ReaderOptions(max_frames=2))
    assert capsys.readouterr().err == ""
