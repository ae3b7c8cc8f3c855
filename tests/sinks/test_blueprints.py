"""The layouts saved in the recordings, read back from the .rrd files as the viewer would."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch

from otas_logs.formats.provenance import Provenance
from otas_logs.frames.records import Frame, SourceTopics
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.sinks.map_recording import MapRecording
from otas_logs.sinks.rerun_recording import RerunRecording, depth_points, heat_map
from otas_logs.stages.prompting import PromptClass, PromptSet
from otas_logs.stages.voxel_scores import VoxelScores
from otas_logs.stages.voxels import VoxelMap

H, W, D = 24, 32, 4
K = CameraIntrinsics(width=W, height=H, fx=20.0, fy=20.0, cx=W / 2, cy=H / 2)
ROAD, TREE = (200, 40, 30), (20, 160, 40)
PROMPTS = PromptSet(
    classes=(
        PromptClass(name="road", positives=("road",), negatives=(), threshold=0.5, color=ROAD),
        PromptClass(name="tree", positives=("tree",), negatives=(), threshold=0.5, color=TREE),
    )
)
HIDDEN_KEYS = {"rerun.controls.RowId", "blueprint", "log_time"}


@dataclass
class View:
    kind: str
    name: str
    origin: str
    contents: list[str] = field(default_factory=list)
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)


def _frame(i: int) -> Frame:
    pose = np.eye(4)
    pose[:3, 3] = (float(i), 0.0, 1.0)
    depth = np.full((H, W), 2.0, np.float32)
    depth[0, 0] = np.nan
    return Frame(
        index=i,
        stamp_ns=1_000_000_000 + i * 100_000_000,
        rgb=np.full((H, W, 3), 90, np.uint8),
        depth_m=depth,
        intrinsics=K,
        world_from_camera=pose,
        frame_id="camera",
        world_frame="world",
        depth_stamp_ns=None,
        info_stamp_ns=0,
        topics=SourceTopics(rgb="/rgb", depth="/depth", camera_info="/info", pose=None),
    )


def _similarity() -> np.ndarray:
    """(2, d, d): road scores 1 on the left half and 0 on the right; tree the other way round."""
    road = np.zeros((D, D), np.float32)
    road[:, : D // 2] = 1.0
    return np.stack([road, 1.0 - road])


@pytest.fixture(scope="module")
def annotation_rrd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("blueprints") / "annotate.rrd"
    recording = RerunRecording(path, recording_id="test", prompts=PROMPTS, provenance=Provenance({}))
    labels = np.zeros((H, W), np.uint8)
    labels[:, : W // 2] = 1
    for i in range(3):
        recording.log_frame(_frame(i), labels, _similarity())
    recording.close()
    return path


def _map_rrd(path: Path, *, keyframes: bool) -> Path:
    n = 5
    voxels = VoxelMap(
        voxel_size_m=0.5,
        origin_m=(0.0, 0.0, 0.0),
        keys=torch.arange(n),
        points_m=torch.rand(n, 3),
        features=torch.nn.functional.normalize(torch.rand(n, 8), dim=1),
        colors_rgb=torch.full((n, 3), 100, dtype=torch.uint8),
        counts=torch.ones(n, dtype=torch.int64),
    )
    scores = VoxelScores(
        class_names=("tree",), raw=torch.rand(1, n), similarity=torch.rand(1, n), labels=torch.ones(n)
    )
    recording = MapRecording(path, recording_id="test", provenance=Provenance({}), keyframes=keyframes)
    if keyframes:
        recording.log_keyframe(_frame(0))
    recording.log_map(voxels, scores, [TREE], np.array([[0.0, 0, 0], [1, 0, 0]]))
    recording.close()
    return path


def _rows(path: Path, *, blueprint: bool) -> dict[str, dict[str, Any]]:
    """Entity path -> component -> the last row's value, in the file's blueprint or recording store."""
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    stores = reader.blueprints() if blueprint else reader.recordings()
    assert len(stores) == 1, stores
    rows: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=stores[0]).to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name not in HIDDEN_KEYS:
                rows.setdefault(chunk.entity_path, {})[name] = batch.column(name).to_pylist()[-1]
    return rows


def _views(path: Path) -> list[View]:
    rows = _rows(path, blueprint=True)
    views = {}
    for entity, row in rows.items():
        if "ViewBlueprint:class_identifier" in row:
            views[entity] = View(
                kind=row["ViewBlueprint:class_identifier"][0],
                name=row["ViewBlueprint:display_name"][0],
                origin=row["ViewBlueprint:space_origin"][0],
            )
    for entity, row in rows.items():
        view_id, _, rest = entity.partition("/ViewContents")
        if view_id not in views:
            continue
        if "ViewContents:query" in row:
            views[view_id].contents = row["ViewContents:query"]
        if rest.startswith("/overrides/"):
            target = "/" + rest.removeprefix("/overrides/").removesuffix("/visualizers")
            views[view_id].overrides[target.replace("//", "/")] = row
    return list(views.values())


def test_the_annotation_recording_saves_a_blueprint_with_a_view_per_purpose(annotation_rrd):
    by_name = {v.name: v for v in _views(annotation_rrd)}
    assert {"similarity: road", "similarity: tree"} <= set(by_name)
    road = by_name["similarity: road"]
    assert road.origin == "similarity/road" and road.kind == "2D"
    plots = [v for v in by_name.values() if v.kind == "TimeSeries"]
    assert [v.origin for v in plots] == ["coverage"]
    assert [v.origin for v in by_name.values() if v.kind == "3D"] == ["world"]
    assert [v.origin for v in by_name.values() if v.kind == "TextDocument"] == ["otas/provenance"]


def test_depth_has_its_own_view_and_is_never_drawn_over_the_colour(annotation_rrd):
    views = _views(annotation_rrd)
    colour = [v for v in views if "$origin/rgb" in v.contents]
    depth = [v for v in views if "$origin/depth" in v.contents]
    assert len(colour) == 1 and len(depth) == 1 and colour[0] is not depth[0]
    assert colour[0].origin == depth[0].origin == "world/camera/image"
    assert colour[0].contents == ["$origin/rgb", "$origin/segmentation"]
    assert depth[0].contents == ["$origin/depth"]
    (world,) = [v for v in views if v.kind == "3D"]
    # in 3D, Rerun would turn the depth image into a second cloud over the coloured points
    assert "- world/camera/image/depth" in world.contents


def test_the_heat_map_has_the_frame_size_and_follows_the_scores(annotation_rrd):
    rows = _rows(annotation_rrd, blueprint=False)
    blob = rows["/similarity/road"]["EncodedImage:blob"][0]
    heat = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert heat.shape == (H, W, 3)  # upsampled from d x d = 4 x 4
    left, right = heat[H // 2, 2].astype(int), heat[H // 2, W - 3].astype(int)
    assert left[0] > left[2] + 50  # turbo at 1: dark red
    assert right[2] > right[0] and right.sum() < left.sum()  # turbo at 0: darker, blue over red


def test_heat_map_clips_scores_outside_zero_to_one():
    assert (heat_map(np.full((2, 2), 7.0), 5, 6) == heat_map(np.ones((2, 2)), 5, 6)).all()
    assert heat_map(np.zeros((2, 2)), 5, 6).shape == (5, 6, 3)


def test_segmentation_is_half_transparent_and_coverage_plots_in_class_colours(annotation_rrd):
    rows = _rows(annotation_rrd, blueprint=False)
    assert rows["/world/camera/image/segmentation"]["SegmentationImage:opacity"] == [0.5]
    for name, (r, g, b) in (("road", ROAD), ("tree", TREE)):
        series = rows[f"/coverage/{name}"]
        assert series["SeriesLines:colors"] == [(r << 24) | (g << 16) | (b << 8) | 0xFF]
        assert series["SeriesLines:names"] == [name]
    assert rows["/coverage/road"]["Scalars:scalars"] == [50.0]


def test_the_trajectory_and_the_depth_points_are_in_the_recording(annotation_rrd):
    rows = _rows(annotation_rrd, blueprint=False)
    (strip,) = rows["/world/trajectory"]["LineStrips3D:strips"]
    assert np.allclose(strip, [[0, 0, 1], [1, 0, 1], [2, 0, 1]])
    points = rows["/world/camera/points"]["Points3D:positions"]
    assert len(points) == (H // 4) * (W // 4) - 1  # every 4th pixel, less the NaN one


def test_depth_points_back_project_in_the_optical_frame():
    depth = np.full((H, W), 2.0, np.float32)
    depth[0, :] = 0.0  # no return
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[12, 16] = (1, 2, 3)
    xyz, colours = depth_points(depth, rgb, K, stride=4)
    assert len(xyz) == len(colours) == (H // 4 - 1) * (W // 4)
    centre = np.flatnonzero((colours == (1, 2, 3)).all(1))
    assert np.allclose(xyz[centre], [[0.0, 0.0, 2.0]])  # the principal point looks straight ahead
    assert np.allclose(xyz[0], [(0 - 16) / 20 * 2, (4 - 12) / 20 * 2, 2.0])  # x right, y down


def test_the_map_shows_rgb_with_pca_and_labels_one_click_away(tmp_path):
    views = _views(_map_rrd(tmp_path / "map.rrd", keyframes=True))
    (world,) = [v for v in views if v.kind == "3D"]
    assert world.origin == "world" and "+ world/**" in world.contents
    hidden = {path for path, row in world.overrides.items() if row.get("EntityBehavior:visible") == [False]}
    assert hidden == {"/world/map/features_pca", "/world/map/labels"}  # rgb stays visible
    assert [v.origin for v in views if v.kind == "2D"] == ["world/camera/image"]


def test_a_map_without_keyframes_has_no_keyframe_view(tmp_path):
    views = _views(_map_rrd(tmp_path / "query.rrd", keyframes=False))
    assert sorted(v.kind for v in views) == ["3D", "TextDocument"]


def test_the_blueprint_module_does_not_import_rerun():
    code = "import sys, otas_logs.sinks.blueprints; assert 'rerun' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_background_class_leaves_the_colour_untinted(annotation_rrd):
    rows = _rows(annotation_rrd, blueprint=False)
    (context,) = rows["/world/camera/image"]["AnnotationContext:context"]
    colours = {c["class_id"]: c["class_description"]["info"]["color"] for c in context}
    assert colours[0] & 0xFF == 0  # alpha 0
    assert colours[1] == (ROAD[0] << 24) | (ROAD[1] << 16) | (ROAD[2] << 8) | 0xFF
