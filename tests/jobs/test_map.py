"""`otas-logs map` and `otas-logs query` on the sample bag: geometry, outputs, oracle 3D IoU, fusion."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from otas_logs.cli import main
from tests.jobs._mcap import decoded, metadata

RANDOM = ["--weights", "random", "--device", "cpu"]
SPATIAL_MAX_DEPTH_M = 100.0  # the spatial preset's (tests/config checks the presets)
GROUND = ("road", "grass", "water")


def _cloud(msg):
    """A decoded PointCloud2 as a numpy structured array."""
    types = {7: "<f4", 6: "<u4", 2: "u1"}
    dtype = np.dtype(
        {
            "names": [f.name for f in msg.fields],
            "formats": [types[f.datatype] for f in msg.fields],
            "offsets": [f.offset for f in msg.fields],
            "itemsize": msg.point_step,
        }
    )
    return np.frombuffer(bytes(msg.data), dtype=dtype, count=msg.width)


def _reader_frames(bag):
    from otas_logs.frames import FrameReader

    return list(FrameReader(bag))


def _cells(frames, d, semantic):
    """Per frame: the library's cell points, each cell's majority ground-truth class and whether
    all its pixels have that class."""
    from otas_logs.stages.cells import cell_geometry, cell_index

    out = []
    for f in frames:
        g = cell_geometry(
            torch.from_numpy(f.depth_m[None]),
            torch.from_numpy(f.rgb[None]),
            torch.from_numpy(f.intrinsics.k[None]),
            torch.from_numpy(f.world_from_camera[None]),
            d,
            max_depth_m=SPATIAL_MAX_DEPTH_M,
        )
        index = cell_index(*f.rgb.shape[:2], d).numpy().reshape(-1)
        classes = semantic[f.stamp_ns].reshape(-1)
        votes = np.zeros((d * d, 8), np.int64)
        np.add.at(votes, (index, classes), 1)
        pure = votes.max(1) == votes.sum(1)  # every pixel of the cell has the class
        out.append((g.points_world_m[0].numpy(), g.valid[0].numpy(), votes.argmax(1), pure))
    return out


@pytest.fixture(scope="module")
def bag(sample_bag):
    from tests._bagdata import read_bag

    return read_bag(sample_bag)


@pytest.fixture(scope="module")
def mapped(sample_bag, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("map")
    out, rrd = out_dir / "run.map.mcap", out_dir / "run.map.rrd"
    args = ["map", str(sample_bag), "-o", str(out), "--rrd", str(rrd), *RANDOM, "--window", "5"]
    assert main([*args, "--prompt", "tree", "--negative", "sky"]) == 0
    return out, rrd


def test_the_map_mcap_decodes_and_names_its_provenance(mapped, sample_bag):
    out, _ = mapped
    by_topic = {c.topic: msg for _, c, _, msg in decoded(out)}
    assert set(by_topic) == {"/otas/map/cloud", "/otas/map/voxels", "/otas/map/trajectory"}
    cloud, voxels = _cloud(by_topic["/otas/map/cloud"]), by_topic["/otas/map/voxels"]
    assert cloud.dtype.names == ("x", "y", "z", "rgb", "count", "tree_similarity", "label")
    assert len(cloud) == voxels.voxels > 100 and voxels.embed_dim == 512
    assert (
        len(voxels.features) == voxels.voxels * 512 and by_topic["/otas/map/cloud"].header.frame_id == "odom"
    )
    centers = np.asarray(voxels.centers).reshape(-1, 3)
    np.testing.assert_array_equal(centers, np.stack([cloud["x"], cloud["y"], cloud["z"]], 1))
    assert cloud["count"].sum() > 12 * 64 * 64 * 0.3 and set(np.unique(cloud["label"])) <= {0, 1}
    assert 0 <= cloud["tree_similarity"].min() <= cloud["tree_similarity"].max() <= 1
    frames = _reader_frames(sample_bag)
    poses = by_topic["/otas/map/trajectory"].poses
    assert len(poses) == 12
    for f, p in zip(frames, poses, strict=True):
        assert np.allclose(
            [p.pose.position.x, p.pose.position.y, p.pose.position.z], f.world_from_camera[:3, 3]
        )
    provenance = metadata(out)["otas_provenance"]
    assert provenance["command"] == "map" and json.loads(provenance["random_weights"]) is True
    assert json.loads(provenance["map"])["voxels"] == len(cloud)


def test_rosbags_decodes_the_map_topics_from_their_schema_texts(mapped):
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from otas_logs.ros.msgdef import split_message_definition

    out, _ = mapped
    with open(out, "rb") as stream:
        reader = make_reader(stream)
        store = get_typestore(Stores.EMPTY)
        for schema in reader.get_summary().schemas.values():
            root, deps = split_message_definition(schema.data.decode())
            types = get_types_from_msg(root, schema.name)
            for name, text in deps.items():
                types.update(
                    get_types_from_msg(text, name if "/msg/" in name else name.replace("/", "/msg/"))
                )
            store.register(types)
        decoded_topics = {
            channel.topic: store.deserialize_cdr(message.data, schema.name)
            for schema, channel, message in reader.iter_messages()
        }
    assert decoded_topics["/otas/map/voxels"].voxels == decoded_topics["/otas/map/cloud"].width


def test_the_recording_verifies_and_rerun_reads_the_cloud(mapped):
    import rerun as rr

    out, rrd = mapped
    rerun = Path(sys.executable).with_name("rerun")
    proc = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    timelines = {}
    for chunk in rr.chunk.RrdReader(str(rrd)).stream().to_chunks():
        timelines.setdefault(chunk.entity_path, set()).update(chunk.timeline_names)
    for entity in ("/world/map/rgb", "/world/map/features_pca", "/world/map/labels", "/world/trajectory"):
        assert timelines[entity] == set(), entity  # static
    assert "stamp" in timelines["/world/camera"] and "stamp" in timelines["/world/camera/image/rgb"]
    components = set()
    for chunk in rr.chunk.McapReader(str(out)).stream().to_chunks():
        if chunk.entity_path == "/otas/map/cloud":
            components.update(f.name for f in chunk.to_record_batch().schema)
    assert "Points3D:positions" in components


def test_ground_cells_lie_at_height_zero_and_trees_on_their_trees(sample_bag, bag):
    """The cell geometry on the sample drive: ground within half a voxel of z = 0; every tree cell
    on a tree of the scene, and a tree seen from several frames falls in the same voxels."""
    from otas_logs.sample.scene import SEMANTIC_CLASSES
    from otas_logs.stages.voxels import pack_voxel_keys

    names = [c.name for c in SEMANTIC_CLASSES]
    trees = bag.scene["trees"]
    per_tree: dict[int, list[set[int]]] = {}
    for points, valid, classes, pure in _cells(_reader_frames(sample_bag), 64, bag.semantic):
        ground = valid & pure & np.isin(classes, [names.index(n) for n in GROUND])
        heights = np.abs(points[ground, 2])  # depth is its own sensor: a rare edge cell is off
        assert ground.sum() > 500 and np.mean(heights < 0.25) > 0.99 and np.median(heights) < 0.05
        tree = valid & pure & (classes == names.index("tree"))
        frame_trees: dict[int, list[int]] = {}
        gaps = []
        for i in np.flatnonzero(tree):
            to_trees = [_tree_gap(points[i], t) for t in trees]
            nearest = int(np.argmin(to_trees))
            gaps.append(to_trees[nearest])
            frame_trees.setdefault(nearest, []).append(i)
        # on the trunk or canopy surface; silhouette cells may take the depth behind the tree
        assert np.mean(np.array(gaps) < 0.25) > 0.98 and np.median(gaps) < 0.05
        for t, cells in frame_trees.items():
            if len(cells) >= 10:  # a view of the tree, not a stray cell
                keys = pack_voxel_keys(torch.from_numpy(points[cells]), 0.5)
                per_tree.setdefault(t, []).append(set(keys.tolist()))
    shared = [views for views in per_tree.values() if len(views) > 1]
    assert shared
    for views in shared:  # most voxels of each view are voxels of the tree's other views too
        for i, view in enumerate(views):
            others = set().union(*(v for j, v in enumerate(views) if j != i))
            assert len(view & others) / len(view) > 0.5


def _tree_gap(p, tree):
    """Distance of a point from a tree's surface (trunk cylinder or canopy sphere)."""
    radial = np.hypot(p[0] - tree["x_m"], p[1] - tree["y_m"])
    trunk = abs(radial - tree["trunk_radius_m"]) if 0 <= p[2] <= tree["trunk_height_m"] else np.inf
    centre = np.array([tree["x_m"], tree["y_m"], tree["trunk_height_m"]])
    canopy = abs(np.linalg.norm(p - centre) - tree["canopy_radius_m"])
    return min(trunk, canopy)


@pytest.fixture(scope="module")
def oracle(bag, cpu):
    from tests.stages._oracle import oracle_encoders

    # grids as fine as the map's d = 64, so the test measures the mapping, not encoder resolution
    return oracle_encoders(bag, cpu, grid=64)


def _class_prompts(*names):
    from otas_logs.sample.scene import SEMANTIC_CLASSES
    from otas_logs.stages.prompting import PALETTE, PromptClass, PromptSet

    every = [c.name for c in SEMANTIC_CLASSES]
    classes = tuple(
        PromptClass(n, (n,), tuple(o for o in every if o != n), 0.5, PALETTE[i]) for i, n in enumerate(names)
    )
    return PromptSet(classes, multi_class=True)


def test_oracle_map_matches_ground_truth_voxels(sample_bag, bag, oracle, tmp_path):
    from otas_logs.config import load_preset
    from otas_logs.jobs.map import MapRequest, build_map
    from otas_logs.sample.scene import SEMANTIC_CLASSES
    from otas_logs.stages.voxels import pack_voxel_keys

    out = tmp_path / "oracle.map.mcap"
    preset = load_preset("spatial")  # all keyframes in one window, the positional prior on
    build_map(MapRequest(sample_bag, out), preset, oracle, _class_prompts("tree", "road"))
    cloud = next(_cloud(msg) for _, c, _, msg in decoded(out, ["/otas/map/cloud"]))
    origin = tuple(json.loads(metadata(out)["otas_provenance"]["map"])["voxel_origin_m"])
    centroids = torch.from_numpy(np.stack([cloud["x"], cloud["y"], cloud["z"]], 1))
    keys = pack_voxel_keys(centroids, 0.5, origin).numpy()  # a voxel's centroid lies in the voxel
    predicted = dict(zip(keys.tolist(), cloud["label"].tolist(), strict=True))
    votes: dict[int, np.ndarray] = {}
    cells = _cells(_reader_frames(sample_bag), 64, bag.semantic)
    low = np.min([points[valid].min(0) for points, valid, _, _ in cells], axis=0)
    assert origin == pytest.approx(tuple(low))  # the grid starts at the cloud's minimum corner
    for points, valid, classes, _ in cells:
        for key, c in zip(
            pack_voxel_keys(torch.from_numpy(points[valid]), 0.5, origin).tolist(),
            classes[valid],
            strict=True,
        ):
            votes.setdefault(key, np.zeros(8, np.int64))[c] += 1
    assert set(votes) == set(predicted)  # the same voxels
    names = [c.name for c in SEMANTIC_CLASSES]
    for label, name in ((1, "tree"), (2, "road")):
        truth = {k for k, v in votes.items() if v.argmax() == names.index(name)}
        found = {k for k, v in predicted.items() if v == label}
        iou = len(truth & found) / len(truth | found)
        print(f"3D IoU {name}: {iou:.3f} ({len(truth)} true voxels, {len(found)} found)")
        assert iou >= 0.8, (name, iou, len(truth), len(found))


class _CellOracle:
    """One-hot ground-truth class per d x d cell: tokens whose clusters cannot depend on the window."""

    model_id = "oracle/cells"
    feature_dim = 8
    accepts_uint8 = True  # asserted below: the map passes the frames' bytes

    def __init__(self, truth, d):
        self.truth, self.d = truth, d

    def grid_size(self, height, width):
        return self.d, self.d

    def encode(self, images):
        from otas_logs.stages.cells import cell_index
        from tests.stages._oracle import image_key

        out = []
        for im in images:
            assert im.dtype == torch.uint8, "the map passes the frames' bytes"
            labels = self.truth[image_key(im.permute(1, 2, 0).numpy())]
            index = cell_index(*labels.shape, self.d).numpy().reshape(-1)
            votes = np.zeros((self.d * self.d, 8), np.int64)
            np.add.at(votes, (index, labels.reshape(-1)), 1)
            out.append(torch.nn.functional.one_hot(torch.from_numpy(votes.argmax(1)), 8).float())
        return torch.stack(out).reshape(len(images), self.d, self.d, 8)


def test_windowed_fusion_equals_one_window(sample_bag, bag, oracle, cpu):
    from otas_logs.config import load_preset
    from otas_logs.models.build import EncoderSet
    from otas_logs.models.weights import WeightsSource
    from otas_logs.stages.spatial import OtasSpatial
    from tests.stages._oracle import ground_truth_by_image

    # without the positional prior and with a world-anchored grid, windows cannot change the result
    overrides = ("alignment.grid_size=32", "alignment.clusters=6", "alignment.pca_components=6")
    overrides += ("spatial.position_weight=0", 'spatial.voxel_origin="world"')
    encoders = EncoderSet(
        _CellOracle(ground_truth_by_image(bag), 32),
        oracle.language,
        oracle.text,
        None,
        cpu,
        WeightsSource("random"),
    )
    frames = _reader_frames(sample_bag)
    maps = []
    for window in (3, 0):
        preset = load_preset("spatial", (*overrides, f"spatial.window={window}"))
        pipeline = OtasSpatial(preset, encoders)
        for i in range(0, len(frames), 4):
            pipeline.add(frames[i : i + 4])
        maps.append(pipeline.finish())
        assert pipeline.times.windows == (4 if window == 3 else 1)
    small, big = maps
    assert torch.equal(small.keys, big.keys) and torch.equal(small.counts, big.counts)
    assert torch.equal(small.colors_rgb, big.colors_rgb)
    assert torch.allclose(small.features, big.features, atol=1e-5)


def test_query_gives_the_similarities_of_mapping_with_the_prompt(mapped, tmp_path):
    out, _ = mapped
    again, ply = tmp_path / "q.mcap", tmp_path / "q.ply"
    args = [
        "query",
        str(out),
        *RANDOM,
        "--prompt",
        "tree",
        "--negative",
        "sky",
        "-o",
        str(again),
        "--ply",
        str(ply),
    ]
    assert main(args) == 0
    first = next(_cloud(m) for *_, m in decoded(out, ["/otas/map/cloud"]))
    second = next(_cloud(m) for *_, m in decoded(again, ["/otas/map/cloud"]))
    np.testing.assert_array_equal(first["tree_similarity"], second["tree_similarity"])
    np.testing.assert_array_equal(first["label"], second["label"])
    header, _, body = ply.read_bytes().partition(b"end_header\n")
    assert b"element vertex %d" % len(first) in header and b"property float tree_similarity" in header
    assert len(body) == len(first) * (4 * 3 + 3 + 4 + 4 + 1)
    assert json.loads(metadata(again)["otas_provenance"]["source_provenance"])["command"] == "map"


def test_bad_inputs_give_one_line_errors(sample_bag, mapped, tmp_path, capsys):
    out, _ = mapped
    runs = [
        (["map", str(sample_bag), "-o", str(tmp_path / "a.mcap"), *RANDOM, "--depth", ""], "needs depth"),
        (["map", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "b.mcap"), *RANDOM], "no such file"),
        (["query", str(sample_bag), *RANDOM, "--prompt", "road"], "not an otas-logs map"),
        (["query", str(out), *RANDOM], "nothing to query"),
        (["query", str(out), *RANDOM, "--prompt", "road", "-o", str(out)], "overwrite the map"),
    ]
    for argv, message in runs:
        assert main(argv) != 0, argv
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.startswith("error: ") and message in err, (argv, err)
    assert not (tmp_path / "a.mcap").exists()


def test_query_threshold_and_classes(mapped, tmp_path, capsys):
    out, _ = mapped
    counts = []
    for threshold in ("0.2", "0.9"):
        assert (
            main(
                [
                    "query",
                    str(out),
                    *RANDOM,
                    "--prompt",
                    "tree",
                    "--negative",
                    "sky",
                    "--threshold",
                    threshold,
                ]
            )
            == 0
        )
        counts.append(int(capsys.readouterr().out.split("tree ")[1].split()[0]))
    assert counts[0] > counts[1]
    classes = tmp_path / "classes.toml"
    classes.write_text(
        '[[class]]\nname = "tree"\nprompts = ["tree"]\n[[class]]\nname = "road"\nprompts = ["road"]\n'
    )
    ply = tmp_path / "two.ply"
    assert main(["query", str(out), *RANDOM, "--classes", str(classes), "--ply", str(ply)]) == 0
    header = ply.read_bytes().split(b"end_header")[0]
    assert b"tree_similarity" in header and b"road_similarity" in header and b"label" in header


def test_a_map_too_large_for_memory_stops_before_encoding_with_one_line(
    sample_bag, tmp_path, capsys, monkeypatch
):
    from otas_logs.stages import window_memory

    monkeypatch.setattr(window_memory, "available_bytes", lambda device: 50 * 2**20)  # 50 MiB free
    out = tmp_path / "big.map.mcap"
    assert main(["map", str(sample_bag), "-o", str(out), *RANDOM]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: OTAS Spatial: clustering 12 keyframes jointly needs about")
    assert "--window N" in err and "--min-translation-m" in err
    assert not out.exists() and list(tmp_path.iterdir()) == []  # nothing left behind


def test_query_takes_the_weights_that_made_the_map(mapped, tmp_path, capsys):
    out, _ = mapped
    assert (
        main(["query", str(out), "--device", "cpu", "--prompt", "tree", "-o", str(tmp_path / "q.mcap")]) == 0
    )
    assert "seeded random weights" in capsys.readouterr().err  # the map's, not the hub's


def test_a_genuine_ros1_bag_is_mapped(sample_noetic_bag, tmp_path):
    out = tmp_path / "ros1.map.mcap"
    args = ["map", str(sample_noetic_bag), "-o", str(out), *RANDOM, "--max-frames", "3"]
    assert main([*args, "--set", "alignment.grid_size=16", "--prompt", "tree"]) == 0
    assert json.loads(metadata(out)["otas_provenance"]["map"])["keyframes"] == 3


def test_a_split_ros1_recording_is_mapped_as_one_log(split_noetic_bags, tmp_path):
    """Keyframes come from every part; those in later parts are posed with the first part's
    /tf_static."""
    out = tmp_path / "split.map.mcap"
    args = ["map", *map(str, split_noetic_bags), "-o", str(out), *RANDOM, "--stride", "5"]
    assert main([*args, "--set", "alignment.grid_size=16", "--prompt", "tree"]) == 0
    provenance = metadata(out)["otas_provenance"]
    assert json.loads(provenance["map"])["keyframes"] == 3  # frames 0, 5, 10: one in each part
    assert len(json.loads(provenance["input_parts"])) == 3


def test_a_log_without_valid_depth_is_an_error_not_an_empty_map(sample_bag, tmp_path, capsys):
    """Before: depth all invalid (0 in 16UC1, NaN in 32FC1) wrote a 0-voxel map with exit 0."""
    from tests.frames.conftest import rewrite_bag

    def no_depth(msg, when):
        msg.data = np.zeros_like(msg.data)
        return msg, when

    depth = "/camera/aligned_depth_to_color/image_raw"
    path = rewrite_bag(sample_bag, tmp_path / "no_depth.mcap", {depth: no_depth})
    out = tmp_path / "empty.map.mcap"
    args = ["map", str(path), "-o", str(out), *RANDOM, "--no-refine", "--max-frames", "2"]
    assert main([*args, "--set", "alignment.grid_size=16"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == (
        f"error: {path}: no valid depth to map: 0 of 2 keyframes on '{depth}' have any valid depth "
        "pixel, and no cell has a depth within spatial.max_depth_m = 100 m"
    )
    assert not out.exists()


def test_a_log_without_depth_names_the_flag_that_exists(sample_bag, tmp_path, capsys):
    from otas_logs.cli import cli
    from tests.frames.conftest import rewrite_bag

    log = rewrite_bag(
        sample_bag, tmp_path / "nodepth.mcap", {}, drop=("/camera/aligned_depth_to_color/image_raw",)
    )
    assert main(["map", str(log), "-o", str(tmp_path / "m.mcap"), *RANDOM]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    flag = err.rsplit("name it with ", 1)[1].rstrip(")")
    assert "no depth topic found" in err and flag == "--depth"
    assert any(flag in p.opts for p in cli.commands["map"].params)


def test_a_damaged_map_is_one_line_naming_it(mapped, tmp_path, capsys):
    """The voxel chunk's bytes damaged (the summary intact): query says the file is corrupt."""
    from mcap.reader import make_reader

    out, _ = mapped
    data = bytearray(out.read_bytes())
    with open(out, "rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[0]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 64] = bytes(64)
    damaged = tmp_path / "damaged.map.mcap"
    damaged.write_bytes(bytes(data))
    assert main(["query", str(damaged), *RANDOM, "--prompt", "tree", "-o", str(tmp_path / "q.mcap")]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
    assert len(err) == 1 and err[0].startswith(f"error: {damaged}: ") and "corrupt" in err[0], err
    assert not (tmp_path / "q.mcap").exists()


def test_spilled_keyframes_go_beside_the_output_and_leave_nothing_behind(
    sample_bag, tmp_path, capsys, monkeypatch
):
    """With no memory budget every keyframe is spilled next to the output; the plan says so, the
    map is made, and the spill folder is gone, after success and after a failure mid-way."""
    from otas_logs.stages import spatial

    out = tmp_path / "spilled.map.mcap"
    args = ["map", str(sample_bag), "-o", str(out), *RANDOM, "--max-frames", "4", "--prompt", "tree"]
    args += ["--set", "alignment.grid_size=16", "--set", "runtime.keyframe_memory_mb=0"]
    seen = []
    real = spatial.OtasSpatial._joint_passes

    def passes(self):
        seen.append(sorted(p.name for p in tmp_path.iterdir()))  # during the passes
        real(self)

    monkeypatch.setattr(spatial.OtasSpatial, "_joint_passes", passes)
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "memory plan: 4 keyframes; " in err
    assert f"0 held in memory (0 MB budget), 4 spilled to {tmp_path}" in err
    assert any(name.startswith(".otas-spill-") for name in seen[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spilled.map.mcap"]

    def fails(self):
        raise KeyboardInterrupt  # Ctrl-C (SIGTERM is raised the same way by the CLI)

    monkeypatch.setattr(spatial.OtasSpatial, "_joint_passes", fails)
    again = tmp_path / "again.map.mcap"
    assert main([*args[:3], str(again), *args[4:]]) == 130
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spilled.map.mcap"]
