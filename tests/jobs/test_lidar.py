"""LiDAR scans labelled from the cameras: annotate, label (SemanticKITTI) and eval --points."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from otas_logs.cli import main
from otas_logs.errors import InputLogError
from otas_logs.formats.semantic_kitti import read_label_file, read_scan_file
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader
from otas_logs.frames.scans import ScanReader
from otas_logs.jobs.scan_labels import ScanLabeller, pose_source
from otas_logs.sample.lidar import LIDAR_TOPIC, TRUTH_TOPIC
from otas_logs.stages.point_labels import PointLabelOptions
from tests._bagdata import read_bag
from tests.jobs._mcap import RANDOM, decoded, header_ns, label_dataset, metadata, raw, road_tree_classes

LABELLED = "/otas/lidar/velodyne_points"


@dataclasses.dataclass
class _Seg:
    """A segmentation double: the ground-truth classes as labels (class id + 1), sure everywhere."""

    labels: np.ndarray
    similarity_full: np.ndarray
    similarity: None = None


def _truth_seg(semantic: np.ndarray) -> _Seg:
    return _Seg((semantic + 1).astype(np.uint8), np.ones((1, *semantic.shape), np.float32))


def _point_truth(path: Path) -> dict[int, np.ndarray]:
    from otas_logs.jobs.evaluate_points import point_truth_by_stamp

    return point_truth_by_stamp(path, TRUTH_TOPIC, np.arange(256, dtype=np.uint8))


def test_ground_truth_masks_label_the_points_they_project_to(sample_lidar_bag):
    """With perfect masks, the projection, the time alignment and the occlusion test are all that
    can go wrong: each class's points get their class."""
    bag, truth = read_bag(sample_lidar_bag), _point_truth(sample_lidar_bag)
    labeller = ScanLabeller(iter(ScanReader(sample_lidar_bag, [LIDAR_TOPIC])), ["/camera"])
    out = []
    for frame in FrameReader(sample_lidar_bag):
        out += labeller.add(frame, _truth_seg(bag.semantic[frame.stamp_ns]))
    out += labeller.finish()
    assert len(out) == 11 and labeller.report.labelled[LIDAR_TOPIC] == 11
    seen = correct = 0
    for labelled in out:
        gt, label = truth[labelled.scan.stamp_ns], labelled.labels.label
        visible = labelled.labels.view >= 0
        seen += visible.sum()
        correct += (label[visible] == gt[visible] + 1).sum()
        assert (label[~visible] == 0).all()
        assert abs(labelled.views[0][1] - labelled.scan.stamp_ns) <= 50_000_000  # the nearest frame
    assert 0.15 < seen / sum(len(t) for t in truth.values()) < 0.3  # a 70 degree camera of 360
    assert correct / seen > 0.97, correct / seen


def test_scans_without_a_camera_frame_near_enough_are_counted_not_labelled(sample_lidar_bag):
    bag = read_bag(sample_lidar_bag)
    labeller = ScanLabeller(
        iter(ScanReader(sample_lidar_bag, [LIDAR_TOPIC])), ["/camera"], PointLabelOptions(max_gap_ms=10.0)
    )
    out = []
    for frame in FrameReader(sample_lidar_bag):
        out += labeller.add(frame, _truth_seg(bag.semantic[frame.stamp_ns]))
    out += labeller.finish()
    # scans start 23 ms after a frame and cameras run at 10 Hz: none is within 10 ms
    assert out == [] and labeller.report.skipped == {f"{LIDAR_TOPIC}: no camera frame within 10 ms": 11}


def test_the_labeller_holds_only_the_frames_a_scan_can_still_use(sample_lidar_bag):
    bag = read_bag(sample_lidar_bag)
    labeller = ScanLabeller(iter(ScanReader(sample_lidar_bag, [LIDAR_TOPIC])), ["/camera"])
    held = []
    for frame in FrameReader(sample_lidar_bag):
        labeller.add(frame, _truth_seg(bag.semantic[frame.stamp_ns]))
        held.append(len(labeller._views["/camera"]))
    assert max(held) <= 3, held


@pytest.fixture(scope="module")
def annotated_lidar(sample_lidar_bag, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("lidar")
    classes = road_tree_classes(out_dir)
    out, rrd = out_dir / "run.otas.mcap", out_dir / "run.rrd"
    args = ["annotate", str(sample_lidar_bag), "-o", str(out), "--rrd", str(rrd), "--classes", str(classes)]
    assert main([*args, *RANDOM, "--foxglove-layout", str(out_dir / "layout.json")]) == 0
    return out, rrd


def test_annotate_publishes_each_scan_with_label_and_score_fields(sample_lidar_bag, annotated_lidar):
    out, _ = annotated_lidar
    scans = decoded(out, [LABELLED])
    originals = {header_ns(m.header): m for _, _, _, m in decoded(sample_lidar_bag, [LIDAR_TOPIC])}
    assert len(scans) == 11
    for _, _, _, msg in scans:
        assert [f.name for f in msg.fields] == ["x", "y", "z", "intensity", "label", "score"]
        assert msg.header.frame_id == "velodyne" and msg.width == originals[header_ns(msg.header)].width
        cloud = np.frombuffer(
            bytes(msg.data), [("xyz", "<f4", 3), ("i", "<f4"), ("label", "<u2"), ("score", "<f4")]
        )
        assert set(np.unique(cloud["label"])) <= {0, 1, 2}
        seen = ~np.isnan(cloud["score"])
        assert 0.1 < seen.mean() < 0.35 and (cloud["label"][~seen] == 0).all()
    times = [t for _, t, _, _ in raw(out)]
    assert times == sorted(times)  # the labelled scans too are written in log-time order


def test_annotate_records_the_lidar_in_provenance_and_the_recording(annotated_lidar):
    out, rrd = annotated_lidar
    lidar = json.loads(metadata(out)["otas_provenance"]["lidar"])
    assert lidar["topics"] == {LIDAR_TOPIC: LABELLED}
    assert lidar["options"]["max_gap_ms"] == 75.0
    from tests.sinks.test_blueprints import _rows

    rows = _rows(rrd, blueprint=False)
    points = rows["/world/lidar/velodyne_points"]
    assert len(points["Points3D:positions"]) == len(points["Points3D:class_ids"]) > 5000
    assert set(points["Points3D:class_ids"]) <= {0, 1, 2}
    context = (
        rows["/world/lidar/velodyne_points"].get("AnnotationContext:context")
        or rows["/world/lidar/velodyne_points"]
    )
    assert context


def test_the_foxglove_layout_shows_the_labelled_scans_coloured_by_label(annotated_lidar):
    layout = json.loads((annotated_lidar[0].parent / "layout.json").read_text())
    topics = layout["configById"]["3D!otas3d"]["topics"]
    assert topics[LABELLED] == {
        "visible": True, "colorField": "label", "colorMode": "colormap", "colorMap": "turbo", "pointSize": 3,
    }  # fmt: skip


def _two_frames(bag: Path, out: Path) -> list[str]:
    return ["annotate", str(bag), "-o", str(out), "--prompt", "road", "--max-frames", "2", *RANDOM]


def test_annotate_leaves_the_ground_truth_cloud_and_says_so(sample_lidar_bag, tmp_path, capsys):
    out = tmp_path / "o.mcap"
    assert main(_two_frames(sample_lidar_bag, out)) == 0
    err = capsys.readouterr().err
    assert f"point cloud {TRUTH_TOPIC} not labelled: it has a 'label' field already" in err
    assert not any(t == f"/otas/lidar{TRUTH_TOPIC}" for t, *_ in raw(out))


def test_lidar_options_are_checked(sample_lidar_bag, tmp_path, capsys):
    out = tmp_path / "o.mcap"
    args = _two_frames(sample_lidar_bag, out)
    assert main([*args, "--lidar", "/points"]) == 2
    assert "--lidar /points: not a point cloud topic" in capsys.readouterr().err and not out.exists()
    assert main([*args, "--lidar", LIDAR_TOPIC, "--no-lidar"]) == 2
    assert main([*args, "--no-lidar"]) == 0
    assert not any(t == LABELLED for t, *_ in raw(out))


@pytest.fixture(scope="module")
def lidar_dataset(sample_lidar_bag, tmp_path_factory):
    return label_dataset(sample_lidar_bag, tmp_path_factory.mktemp("lidar-dataset"), "--every-s", "0.3")


def test_label_writes_a_semantic_kitti_sequence_per_log(sample_lidar_bag, lidar_dataset):
    dataset = lidar_dataset
    folder = dataset / "lidar" / "sample_lidar" / "velodyne_points"
    rows = [json.loads(line) for line in (dataset / "manifest.jsonl").read_text().splitlines()]
    frames = [r for r in rows if "kind" not in r]
    scans = [r for r in rows if r.get("kind") == "scan"]
    assert len(frames) == 4 and len(scans) == 4  # one scan within 75 ms of each kept frame
    bins, labels = sorted((folder / "velodyne").glob("*.bin")), sorted((folder / "labels").glob("*.label"))
    assert (
        [p.name for p in bins]
        == [f"{i:06d}.bin" for i in range(4)]
        == [p.with_suffix(".bin").name for p in labels]
    )
    truth = _point_truth(sample_lidar_bag)
    for row, bin_path, label_path in zip(scans, bins, labels, strict=True):
        points, label = read_scan_file(bin_path), read_label_file(label_path)
        assert len(points) == len(label) == row["count"] == len(truth[row["stamp_ns"]])
        assert row["points"] == f"lidar/sample_lidar/velodyne_points/velodyne/{bin_path.name}"
        assert set(np.unique(label)) <= {0, 1, 2, 3}  # unlabelled, road, tree, background
        assert (label > 0).sum() == row["seen"] >= sum(row["points_per_class"].values())
        assert (label == 3).sum() == row["seen"] - sum(row["points_per_class"].values())
    poses = np.loadtxt(folder / "poses.txt").reshape(-1, 3, 4)
    np.testing.assert_allclose(poses[0], np.eye(4)[:3], atol=1e-9)  # relative to the first scan
    assert 0.2 < poses[-1][0, 3] < 2.0  # the rover drove on along x
    assert len(np.loadtxt(folder / "times.txt")) == 4
    config = yaml.safe_load((folder / "semantic-kitti.yaml").read_text())
    assert config["labels"] == {0: "unlabelled", 1: "road", 2: "tree", 3: "background"}
    assert config["learning_ignore"] == {0: True, 1: False, 2: False, 3: False}
    assert config["learning_map"] == {0: 0, 1: 1, 2: 2, 3: 3}
    assert "Tr:" in (folder / "calib.txt").read_text()
    job = json.loads((dataset / "job.json").read_text())
    assert "lidar/sample_lidar" in job["logs"]["sample_lidar"]["outputs"]


def test_eval_points_scores_the_scans_against_their_ground_truth(sample_lidar_bag, tmp_path, capsys):
    report = tmp_path / "r.md"
    args = [
        "eval",
        str(sample_lidar_bag),
        "--format",
        "log",
        "--points",
        "--max-frames",
        "4",
        "--report",
        str(report),
    ]
    assert main([*args, *RANDOM]) == 0
    text = report.read_text()
    assert "small (LiDAR points)" in text and "seen by a camera and scored" in text
    assert "mIoU " in text and "classes the ground truth has" in text
    assert main(["eval", str(sample_lidar_bag), "--format", "orfd", "--points", *RANDOM]) == 2


def test_oracle_point_labels_follow_the_ground_truth(sample_lidar_bag, cpu):
    """Oracle encoders through OTAS 2D and the scan labelling: the classes' points IoU."""
    from otas_logs.config import load_preset
    from otas_logs.jobs.evaluate_points import evaluate_points
    from otas_logs.stages.prompting import PromptClass, PromptSet
    from tests.stages._oracle import oracle_encoders

    encoders = oracle_encoders(read_bag(sample_lidar_bag), cpu)
    preset = dataclasses.replace(load_preset("large", refine=False), alignment=load_preset("small").alignment)
    names = ("road", "grass", "tree")
    prompts = PromptSet(
        tuple(PromptClass(n, (n,), ("sky",), 0.5, (0, 0, 0)) for n in names), multi_class=True
    )
    run = evaluate_points(
        sample_lidar_bag, preset, encoders, prompts, lidar_topic=LIDAR_TOPIC, truth_topic=TRUTH_TOPIC
    )
    iou = {m.name: m.pooled["iou"] for m in run.metrics}
    assert run.frames == 11 and iou["road"] > 0.6 and iou["grass"] > 0.75 and iou["tree"] > 0.65, iou


def test_labels_from_a_map_give_every_voxel_one_label_across_scans(sample_lidar_bag, tmp_path):
    import torch

    from otas_logs.formats.stored_map import read_map
    from otas_logs.stages.voxels import pack_voxel_keys

    classes = road_tree_classes(tmp_path)
    built = tmp_path / "map.mcap"
    assert main(["map", str(sample_lidar_bag), "-o", str(built), "--classes", str(classes), *RANDOM[:4]]) == 0
    out = tmp_path / "o.mcap"
    args = [
        "annotate",
        str(sample_lidar_bag),
        "-o",
        str(out),
        "--classes",
        str(classes),
        "--lidar-map",
        str(built),
    ]
    assert main([*args, *RANDOM]) == 0
    voxels = read_map(built).voxels
    stored = {int(k) for k in voxels.keys}
    by_voxel: dict[int, set[int]] = {}
    labelled = {header_ns(m.header): m for _, _, _, m in decoded(out, [LABELLED])}
    assert len(labelled) == 11
    layout = [("xyz", "<f4", 3), ("i", "<f4"), ("label", "<u2"), ("score", "<f4")]
    for scan in ScanReader(sample_lidar_bag, [LIDAR_TOPIC]):
        cloud = np.frombuffer(bytes(labelled[scan.stamp_ns].data), layout)
        keys = pack_voxel_keys(torch.from_numpy(scan.points_world_m), voxels.voxel_size_m, voxels.origin_m)
        for key, label, score in zip(
            keys.tolist(), cloud["label"].tolist(), cloud["score"].tolist(), strict=True
        ):
            if key in stored:
                by_voxel.setdefault(key, set()).add(label)
            else:
                assert label == 0 and np.isnan(score)
    assert len(by_voxel) > 100 and all(len(labels) == 1 for labels in by_voxel.values())
    provenance = json.loads(metadata(out)["otas_provenance"]["lidar"])
    assert provenance["labels_from"] == "map" and provenance["map"] == str(built)


def test_several_cameras_each_label_the_points_they_see(tmp_path):
    """Three cameras, 55 degrees apart: more of each scan is seen, every camera decides some points,
    and with ground-truth masks the points still get their own class."""
    from otas_logs.frames.options import ReaderOptions
    from otas_logs.sample import SampleOptions, write_sample_bag
    from otas_logs.sample.cameras import sample_cameras
    from otas_logs.sources import images
    from otas_logs.sources.messages import open_message_stream

    path = tmp_path / "rig.mcap"
    write_sample_bag(path, SampleOptions(frames=4, width=160, height=120, seed=3, cameras=3, lidar=True))
    cameras = sample_cameras(3)
    semantic = {}
    for message in open_message_stream(path, [c.semantic_topic for c in cameras]):
        msg = message.decoded()
        semantic[message.topic, header_ns(msg.header)] = images.image_to_rgb(msg)[..., 0]
    topic_of = {c.namespace: c.semantic_topic for c in cameras}
    reader = FrameReader(path, ReaderOptions(camera="all"))
    labeller = ScanLabeller(iter(ScanReader(path, [LIDAR_TOPIC])), [c.camera for c in reader.cameras])
    out = []
    for frame in reader:
        out += labeller.add(frame, _truth_seg(semantic[topic_of[frame.camera], frame.stamp_ns]))
    out += labeller.finish()
    truth = _point_truth(path)
    assert len(out) == 3
    for labelled in out:
        assert {camera for camera, _ in labelled.views} == {"/camera", "/camera_left", "/camera_right"}
        view = labelled.labels.view
        assert set(np.unique(view[view >= 0])) == {0, 1, 2}
        assert 0.4 < (view >= 0).mean() < 0.7  # three 70 degree cameras, overlapping
        seen = view >= 0
        gt = truth[labelled.scan.stamp_ns]
        assert (labelled.labels.label[seen] == gt[seen] + 1).mean() > 0.95


def _truth_folder(
    sample_lidar_bag,
    root: Path,
    ids: dict[int, int],
    *,
    folder: str,
    stamps: bool,
    only: list[int] | None = None,
) -> Path:
    """The sample's per-point ground truth as label files of another ontology (sample id -> id),
    of every scan or of the scans stamped ``only``."""
    from otas_logs.jobs.evaluate_points import point_truth_by_stamp

    truth = point_truth_by_stamp(sample_lidar_bag, TRUTH_TOPIC, np.arange(256, dtype=np.uint8))
    (root / folder).mkdir(parents=True)
    ordered = only if only is not None else sorted(truth)
    table = np.zeros(256, np.uint32)
    for sample_id, their_id in ids.items():
        table[sample_id] = their_id
    for i, stamp in enumerate(ordered):
        table[truth[stamp]].astype("<u4").tofile(root / folder / f"{i:06d}.label")
    if stamps:
        (root / "stamps.txt").write_text("".join(f"{s}\n" for s in ordered))
    return root


def test_eval_scores_label_files_against_semantic_kitti_ground_truth(
    sample_lidar_bag, lidar_dataset, tmp_path
):
    predicted = lidar_dataset / "lidar" / "sample_lidar" / "velodyne_points"
    # road -> road (40), grass -> terrain (72), tree -> vegetation (70), rock -> other-object (99)
    kitti = {1: 40, 2: 72, 3: 70, 4: 99, 5: 49}
    truth = _truth_folder(sample_lidar_bag, tmp_path / "kitti", kitti, folder="labels", stamps=True)
    out = tmp_path / "r.json"
    args = ["eval", str(predicted), "--format", "semantickitti", "--truth", str(truth), "--json", str(out)]
    assert main([*args, "--class-map", "tree=70+71"]) == 0
    (run,) = json.loads(out.read_text())
    # the same counts, computed from the files here: scored are the points a camera saw
    stamps = [int(s) for s in (predicted / "stamps.txt").read_text().split()]
    all_stamps = [int(s) for s in (truth / "stamps.txt").read_text().split()]
    tp = fp = fn = 0
    for i, stamp in enumerate(stamps):
        ours = read_label_file(predicted / "labels" / f"{i:06d}.label")
        theirs = read_label_file(truth / "labels" / f"{all_stamps.index(stamp):06d}.label")
        seen = ours > 0
        tp += int(((ours == 1) & (theirs == 40) & seen).sum())
        fp += int(((ours == 1) & (theirs != 40) & seen).sum())
        fn += int(((ours != 1) & (theirs == 40) & seen).sum())
    road = next(c for c in run["classes"] if c["name"] == "road")
    assert (road["tp"], road["fp"], road["fn"]) == (tp, fp, fn) and tp + fn > 0
    assert run["protocol"] == "semantickitti (semantickitti)" and run["frames"] == 4
    assert "unlabelled (no camera saw them), not scored" in run["notes"][1]
    present = [c for c in run["classes"] if c["tp"] + c["fn"] > 0]
    miou = 100 * sum(c["pooled"]["iou"] for c in present) / len(present)
    assert run["notes"][0].startswith(f"mIoU {miou:.2f}% over the {len(present)} classes")


def test_rellis_label_files_pair_by_name_and_unknown_classes_are_said(
    sample_lidar_bag, lidar_dataset, tmp_path, capsys
):
    predicted = lidar_dataset / "lidar" / "sample_lidar" / "velodyne_points"
    rellis = {1: 1, 2: 3, 3: 4, 4: 34, 5: 6}  # dirt, grass, tree, rubble, water
    folder = "os1_cloud_node_semantickitti_label_id"
    ours = [int(s) for s in (predicted / "stamps.txt").read_text().split()]
    truth = _truth_folder(
        sample_lidar_bag, tmp_path / "rellis", rellis, folder=folder, stamps=False, only=ours
    )
    args = [
        "eval",
        str(predicted),
        "--format",
        "semantickitti",
        "--truth",
        str(truth),
        "--ontology",
        "rellis",
    ]
    assert main(args) == 2
    assert "class 'road' is not in the ground truth's classes" in capsys.readouterr().err
    assert main([*args, "--class-map", "road=1"]) == 0  # files 000000.. paired by name
    assert main([*args, "--class-map", "road=x"]) == 2


def test_info_says_which_point_clouds_are_labelled(sample_lidar_bag, capsys):
    assert main(["info", str(sample_lidar_bag)]) == 0
    text = capsys.readouterr().out
    assert "lidar (scans annotate and label label from the cameras):\n  /velodyne_points\n" in text
    assert main(["info", str(sample_lidar_bag), "--json"]) == 0
    lidar = json.loads(capsys.readouterr().out)["lidar"]
    assert lidar["labelled"] == [LIDAR_TOPIC] and TRUTH_TOPIC in lidar["not_labelled"][0]


def test_prompt_says_it_leaves_the_labelled_scans_out(annotated_lidar, tmp_path, capsys):
    out = tmp_path / "re.mcap"
    assert main(["prompt", str(annotated_lidar[0]), "-o", str(out), "--prompt", "sky", *RANDOM[:4]]) == 0
    assert f"the labelled scans ({LABELLED}) are left out" in capsys.readouterr().err
    assert not any(t == LABELLED for t, *_ in raw(out))


def test_scans_follow_the_frames_pose_topic(sample_lidar_bag):
    """With --pose-topic the frames take their poses from it, and so do the scans (the dynamic TF
    set aside): the sample's odometry carries the TF's poses, so the points land in the same place."""
    from otas_logs.frames.scans import PoseSource

    by_tf = list(ScanReader(sample_lidar_bag, [LIDAR_TOPIC]))
    by_odom = list(ScanReader(sample_lidar_bag, [LIDAR_TOPIC], pose=PoseSource("/odom", "nav_msgs/Odometry")))
    assert len(by_tf) == len(by_odom) == 11
    for a, b in zip(by_tf, by_odom, strict=True):
        assert b.deskewed and b.world_frame == "odom"
        np.testing.assert_allclose(a.points_world_m, b.points_world_m, atol=1e-6)
    reader = FrameReader(sample_lidar_bag, ReaderOptions(pose_topic="/odom"))
    assert pose_source(reader) == PoseSource("/odom", "nav_msgs/Odometry", None)
    assert pose_source(FrameReader(sample_lidar_bag)) is None


def test_scans_and_cameras_in_different_world_frames_are_refused(sample_lidar_bag):
    bag = read_bag(sample_lidar_bag)
    scans = iter(ScanReader(sample_lidar_bag, [LIDAR_TOPIC], world_frame="base_link"))
    labeller = ScanLabeller(scans, ["/camera"])
    with pytest.raises(
        InputLogError, match="the scans are placed in 'base_link', the camera /camera in 'odom'"
    ):
        for frame in FrameReader(sample_lidar_bag):
            labeller.add(frame, _truth_seg(bag.semantic[frame.stamp_ns]))


def test_a_camera_that_stops_does_not_make_the_scans_wait_forever(sample_lidar_bag, monkeypatch):
    from otas_logs.jobs import scan_labels

    monkeypatch.setattr(scan_labels, "MAX_PENDING_SCANS", 2)
    bag = read_bag(sample_lidar_bag)
    # a second camera that gave one frame and stopped: the horizon never passes it
    labeller = ScanLabeller(iter(ScanReader(sample_lidar_bag, [LIDAR_TOPIC])), ["/camera", "/stopped"])
    frames = list(FrameReader(sample_lidar_bag))
    stopped = dataclasses.replace(frames[0], camera="/stopped")
    labeller.add(stopped, _truth_seg(bag.semantic[frames[0].stamp_ns]))
    waiting = []
    for frame in frames:
        labeller.add(frame, _truth_seg(bag.semantic[frame.stamp_ns]))
        waiting.append(len(labeller._pending))
    assert max(waiting) <= 2 and len(labeller.finish()) <= 2


def test_scans_are_read_ahead_on_a_thread_and_its_errors_are_raised_here():
    import threading

    from otas_logs.frames.scans import read_ahead

    def failing():
        yield 1
        yield 2
        raise InputLogError("scan 3 is broken")

    got = []
    with pytest.raises(InputLogError, match="scan 3 is broken"):
        got.extend(read_ahead(failing()))
    assert got == [1, 2]
    early = read_ahead(iter(range(100)), size=2)
    assert next(early) == 0
    early.close()  # the consumer stops: the reader thread ends too
    assert not any(t.name == "otas-scan-reader" and t.is_alive() for t in threading.enumerate())


def test_a_lidar_map_that_is_no_map_and_a_folder_without_its_class_map_are_refused(
    sample_lidar_bag, sample_bag, tmp_path, capsys
):
    out = tmp_path / "o.mcap"
    assert main([*_two_frames(sample_lidar_bag, out), "--lidar-map", str(sample_bag)]) == 1
    assert f"{sample_bag}: no /otas/map/voxels topic: not an otas-logs map" in capsys.readouterr().err
    assert not out.exists()
    (tmp_path / "seq" / "labels").mkdir(parents=True)
    args = ["eval", str(tmp_path / "seq"), "--format", "semantickitti", "--truth", str(tmp_path / "seq")]
    assert main(args) == 2
    assert "no semantic-kitti.yaml (not a `label` LiDAR folder)" in capsys.readouterr().err
    assert main(args[:4]) == 2
    assert "--format semantickitti needs --truth" in capsys.readouterr().err
