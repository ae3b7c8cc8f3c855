"""Every camera in one run: ``annotate --camera all`` writes each camera's topics apart, and every
consumer follows (``prompt`` re-prompts each camera, the Rerun blueprint and the Foxglove layout
have a view per camera, ``tune`` picks a camera, ``label`` writes per-camera files and manifest
rows). The two-camera rig is written the way RealSense drivers and ``ros2 bag record`` write it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from otas_logs.cli import main
from otas_logs.formats.provenance import read_provenance
from otas_logs.sources.mcap_chunks import require_summary
from tests._drivers import write_driver_log
from tests.jobs._mcap import RANDOM, decoded, header_ns

FRONT, LEFT = "/robot/cam_front", "/robot/cam_left"
SEGMENTS = {FRONT: "robot/cam_front", LEFT: "robot/cam_left"}
KEYS = {FRONT: "robot_cam_front", LEFT: "robot_cam_left"}
PROMPT = ["--prompt", "road", "--negative", "sky"]


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    return write_driver_log(tmp_path_factory.mktemp("rig") / "rig", "rig")


@pytest.fixture(scope="module")
def annotated(rig, tmp_path_factory):
    """The rig annotated with --camera all in batches of 4; ``batches``: the sizes the models saw."""
    from otas_logs.stages.pipeline import Otas2D

    out = tmp_path_factory.mktemp("annotated")
    paths = {"mcap": out / "rig.otas.mcap", "rrd": out / "rig.rrd", "layout": out / "rig.layout.json"}
    args = ["annotate", str(rig), "-o", str(paths["mcap"]), "--rrd", str(paths["rrd"]), "--batch-size", "4"]
    args += ["--foxglove-layout", str(paths["layout"]), "--camera", "all", *RANDOM, *PROMPT]
    sizes: list[int] = []
    run = Otas2D.run

    def counted(self, images):
        sizes.append(len(images))
        return run(self, images)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(Otas2D, "run", counted)
        assert main(args) == 0
    return {**paths, "batches": sizes}


def _topics(path):
    return {c.topic for c in require_summary(path).channels.values()}


def _by_topic(path, topics):
    out: dict[str, list] = {}
    for _, channel, _, msg in decoded(path, topics):
        out.setdefault(channel.topic, []).append(msg)
    return out


def test_each_camera_has_its_own_annotation_topics(annotated, rig):
    out = annotated["mcap"]
    ours = {t for t in _topics(out) if t.startswith("/otas/")}
    assert ours == {
        f"/otas/{seg}/{leaf}"
        for seg in SEGMENTS.values()
        for leaf in ("road/mask", "road/similarity", "overlay/compressed", "tokens")
    }
    colour = _by_topic(out, [f"{c}/color/image_raw" for c in SEGMENTS])
    masks = _by_topic(out, [f"/otas/{s}/road/mask" for s in SEGMENTS.values()])
    for camera, seg in SEGMENTS.items():
        own = masks[f"/otas/{seg}/road/mask"]
        images = colour[f"{camera}/color/image_raw"]
        # each camera's masks are stamped and framed as that camera's own images
        assert [header_ns(m.header) for m in own] == [header_ns(m.header) for m in images]
        assert {m.header.frame_id for m in own} == {images[0].header.frame_id}
        assert images[0].header.frame_id == f"{camera.rsplit('/', 1)[1]}_color_optical_frame"


def test_the_provenance_lists_every_camera_and_its_topics(annotated):
    provenance = read_provenance(annotated["mcap"])
    cameras = provenance["cameras"]
    assert [(c["camera"], c["annotations"]) for c in cameras] == [
        (FRONT, "/otas/robot/cam_front"),
        (LEFT, "/otas/robot/cam_left"),
    ]
    assert cameras[1]["rgb"] == f"{LEFT}/color/image_raw"
    assert cameras[1]["depth"] == f"{LEFT}/aligned_depth_to_color/image_raw"
    assert "reader_topics" not in provenance  # one camera's topics would misname the others


def test_one_camera_keeps_the_plain_names(rig, tmp_path, capsys):
    out = tmp_path / "left.mcap"
    assert main(["annotate", str(rig), "-o", str(out), "--camera", LEFT, *RANDOM, *PROMPT]) == 0
    assert {t for t in _topics(out) if t.startswith("/otas/")} == {
        "/otas/road/mask",
        "/otas/road/similarity",
        "/otas/overlay/compressed",
        "/otas/tokens",
    }
    provenance = read_provenance(out)
    assert [(c["camera"], c["annotations"]) for c in provenance["cameras"]] == [(LEFT, "/otas")]
    assert provenance["reader_topics"]["rgb"] == f"{LEFT}/color/image_raw"
    assert "frames by camera" not in capsys.readouterr().out


def test_frames_of_every_camera_share_the_model_batches(annotated):
    # 10 frames of two cameras, one image size: not [4, 1] per camera
    assert annotated["batches"] == [4, 4, 2]


def test_the_recording_has_a_view_and_entities_per_camera(annotated):
    from tests.sinks.test_blueprints import _rows, _views

    views = {v.name: v for v in _views(annotated["rrd"])}
    for camera, key in KEYS.items():
        colour = views[f"colour + segmentation: {camera}"]
        assert colour.origin == f"world/cameras/{key}/image"
        assert views[f"depth: {camera}"].origin == f"world/cameras/{key}/image"
        assert views[f"similarity: road: {camera}"].origin == f"similarity/{key}/road"
    three_d = views["3D: cameras, paths, depth points"]
    assert three_d.origin == "world"
    for key in KEYS.values():  # no camera's depth drawn as a second cloud, nor its labels as a texture
        assert {f"- world/cameras/{key}/image/depth", f"- world/cameras/{key}/image/segmentation"} <= set(
            three_d.contents
        )
    entities = set(_rows(annotated["rrd"], blueprint=False))
    for key in KEYS.values():
        assert {
            f"/world/cameras/{key}",
            f"/world/cameras/{key}/image/rgb",
            f"/world/cameras/{key}/image/depth",
            f"/world/cameras/{key}/image/segmentation",
            f"/world/trajectories/{key}",
            f"/similarity/{key}/road",
            f"/coverage/{key}/road",
        } <= entities
    assert "/world/camera/image/rgb" not in entities


def test_the_foxglove_layout_has_panels_per_camera(annotated):
    layout = json.loads(annotated["layout"].read_text())
    panels = {c["title"]: c for k, c in layout["configById"].items() if k.startswith("Image!")}
    present = _topics(annotated["mcap"])
    for camera, seg in SEGMENTS.items():
        assert (
            panels[f"{camera}: OTAS overlay"]["imageMode"]["imageTopic"] == f"/otas/{seg}/overlay/compressed"
        )
        assert (
            panels[f"{camera}: colour image"]["imageMode"]["calibrationTopic"]
            == f"{camera}/color/camera_info"
        )
        assert panels[f"{camera}: mask: road"]["imageMode"]["imageTopic"] == f"/otas/{seg}/road/mask"
        assert f"{camera}: depth" in panels
    assert {p["imageMode"]["imageTopic"] for p in panels.values()} <= present
    shown = set(layout["configById"]["3D!otas3d"]["topics"])
    assert {f"/otas/{s}/overlay/compressed" for s in SEGMENTS.values()} <= shown


def test_prompt_re_prompts_every_camera_and_gives_annotates_masks(annotated, tmp_path, capsys):
    out, rrd = tmp_path / "again.mcap", tmp_path / "again.rrd"
    args = ["prompt", str(annotated["mcap"]), "-o", str(out), "--rrd", str(rrd), *RANDOM, *PROMPT]
    assert main(args) == 0
    assert "wrote " + str(rrd) + ": 10 of 10 frames with their camera frame" in capsys.readouterr().out
    masks = [f"/otas/{s}/road/mask" for s in SEGMENTS.values()]
    before, after = _by_topic(annotated["mcap"], masks), _by_topic(out, masks)
    for topic in masks:
        assert len(after[topic]) == 5
        assert [bytes(m.data) for m in after[topic]] == [bytes(m.data) for m in before[topic]]
    provenance = read_provenance(out)
    assert [c["annotations"] for c in provenance["cameras"]] == [
        "/otas/robot/cam_front",
        "/otas/robot/cam_left",
    ]
    from tests.sinks.test_blueprints import _rows

    entities = set(_rows(rrd, blueprint=False))
    assert {f"/world/cameras/{k}/image/depth" for k in KEYS.values()} <= entities


def test_prompt_without_passthrough_keeps_every_cameras_stream(annotated, tmp_path):
    out = tmp_path / "slim.mcap"
    args = ["prompt", str(annotated["mcap"]), "-o", str(out), "--no-passthrough", *RANDOM, "--prompt", "tree"]
    assert main(args) == 0
    kept = {
        t for t in _topics(out) if not t.endswith(("/tree/mask", "/tree/similarity", "/overlay/compressed"))
    }
    assert kept == {
        t
        for camera, seg in SEGMENTS.items()
        for t in (f"{camera}/color/image_raw", f"{camera}/color/camera_info", f"/otas/{seg}/tokens")
    }
    assert {f"/otas/{s}/tree/mask" for s in SEGMENTS.values()} <= _topics(out)


def test_tune_samples_every_camera_or_the_one_named(annotated):
    import otas_logs
    from otas_logs.errors import UsageError
    from otas_logs.models.build import build_text_encoder
    from otas_logs.tune.session import load_sample

    setup = otas_logs.resolve_models("small", refine=False, weights="random", device="cpu")
    text = build_text_encoder(setup.preset, setup.weights, setup.runtime, warn=False)
    path = annotated["mcap"]
    every = load_sample(path, text, frames=10)
    assert sorted(f.camera for f in every) == [FRONT] * 5 + [LEFT] * 5
    assert all(f.rgb is not None for f in every)  # each matched to its own camera's image
    left = load_sample(path, text, frames=3, camera=LEFT)
    assert [f.camera for f in left] == [LEFT] * 3
    assert [f.frame_id for f in left] == ["cam_left_color_optical_frame"] * 3
    assert [f.camera for f in load_sample(path, text, frames=2, camera="robot/cam_front")] == [FRONT] * 2
    with pytest.raises(UsageError, match=r"`camera` '/robot/cam_back' is not a camera of the annotated log"):
        load_sample(path, text, camera="/robot/cam_back")


def test_tune_refuses_an_unknown_camera_before_any_model_loads(annotated, capsys):
    args = ["tune", str(annotated["mcap"]), "--camera", "/nowhere", *RANDOM]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--camera '/nowhere' is not a camera" in err and "models:" not in err


def _label(rig, tmp_path, *extra):
    """``label`` on the rig's bare MCAP (inside its rosbag2 folder): (log, dataset, manifest rows)."""
    log = next(rig.glob("*.mcap"))
    classes = tmp_path / "classes.toml"
    classes.write_text('[[class]]\nname = "road"\nprompts = ["road"]\n')
    dataset = tmp_path / "ds"
    assert main(["label", str(log), "-o", str(dataset), "--classes", str(classes), *RANDOM, *extra]) == 0
    rows = [json.loads(line) for line in (dataset / "manifest.jsonl").read_text().splitlines()]
    return log, dataset, rows


def test_label_writes_each_cameras_frames_apart_and_spaces_each_on_its_own(rig, tmp_path):
    import cv2

    log, dataset, rows = _label(rig, tmp_path, "--format", "png,coco", "--every-s", "0.2")
    # 5 frames at 10 Hz: stamps 0, 0.2, 0.4 s of each camera, not one spacing over both
    assert sorted(r["camera"] for r in rows) == [FRONT] * 3 + [LEFT] * 3
    stem = log.stem
    for row in rows:
        key = KEYS[row["camera"]]
        assert row["image"] == f"images/{stem}/{key}/{row['stamp_ns']}.jpg"
        assert row["mask"] == f"masks/{stem}/{key}/{row['stamp_ns']}.png"
        mask = cv2.imread(str(dataset / row["mask"]), cv2.IMREAD_UNCHANGED)
        assert mask.shape == (row["height"], row["width"]) and mask.dtype == np.uint8
    coco = json.loads((dataset / "coco" / f"{stem}.json").read_text())
    assert sorted(i["camera"] for i in coco["images"]) == [FRONT] * 3 + [LEFT] * 3
    assert {i["file_name"] for i in coco["images"]} == {r["image"] for r in rows}


def test_the_output_of_several_cameras_stays_in_log_time_order(tmp_path):
    """The sample's cameras have their own latencies: frames settle in another order than logged."""
    from mcap.reader import make_reader

    from otas_logs.sample import SampleOptions, write_sample_bag

    log = write_sample_bag(
        tmp_path / "two.mcap", SampleOptions(frames=4, width=64, height=48, cameras=2)
    ).path
    out = tmp_path / "two.otas.mcap"
    assert main(["annotate", str(log), "-o", str(out), "--camera", "all", *RANDOM, *PROMPT]) == 0
    with open(out, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times) and len(times) > 100


def test_label_reads_the_camera_named(rig, tmp_path):
    log, dataset, rows = _label(rig, tmp_path, "--camera", LEFT)
    assert [r["camera"] for r in rows] == [LEFT] * 5
    assert all(r["image"] == f"images/{log.stem}/{r['stamp_ns']}.jpg" for r in rows)  # one camera: flat
    job = json.loads((dataset / "job.json").read_text())
    assert job["config"]["camera"] == LEFT
