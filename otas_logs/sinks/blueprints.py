"""The layouts the Rerun recordings open with, and the entity paths they lay out.

Without a blueprint Rerun guesses: it draws depth over the colour image and shows one of a map's
three point layers. These pure functions build ``rerun.blueprint`` objects from what a recording
holds (class names, whether there are keyframes); the recordings save them as the file's default
blueprint. ``rerun`` is imported inside the functions: importing this module costs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from otas_logs.formats.annotated import camera_keys

__all__ = [
    "CAMERA",
    "COVERAGE",
    "DEPTH",
    "IMAGE",
    "LIDAR",
    "MAP_LABELS",
    "MAP_PCA",
    "MAP_RGB",
    "POINTS",
    "PROVENANCE",
    "RGB",
    "SEGMENTATION",
    "SIMILARITY",
    "TRAJECTORY",
    "WORLD",
    "CameraEntities",
    "annotation_blueprint",
    "camera_entities",
    "coverage_path",
    "lidar_path",
    "map_blueprint",
    "similarity_path",
]

WORLD = "world"
CAMERA = f"{WORLD}/camera"
IMAGE = f"{CAMERA}/image"  # the pinhole: its children are in pixel coordinates
RGB = f"{IMAGE}/rgb"
DEPTH = f"{IMAGE}/depth"
SEGMENTATION = f"{IMAGE}/segmentation"
POINTS = f"{CAMERA}/points"  # back-projected depth, in the camera's optical frame
TRAJECTORY = f"{WORLD}/trajectory"
MAP_RGB = f"{WORLD}/map/rgb"
MAP_PCA = f"{WORLD}/map/features_pca"
MAP_LABELS = f"{WORLD}/map/labels"
SIMILARITY = "similarity"
COVERAGE = "coverage"
PROVENANCE = "otas/provenance"

# Tabs instead of a grid past this many classes: a grid of ten heat maps has no readable cell.
_GRID_CLASSES = 4


LIDAR = f"{WORLD}/lidar"  # labelled scans, in the world frame: world/lidar/<scan topic>


def lidar_path(scan_topic: str) -> str:
    return f"{LIDAR}/{scan_topic.strip('/')}"


def similarity_path(name: str) -> str:
    return f"{SIMILARITY}/{name}"


def coverage_path(name: str) -> str:
    return f"{COVERAGE}/{name}"


@dataclass(frozen=True)
class CameraEntities:
    """One camera's entity paths. The only camera of a recording is ``world/camera``; several are
    ``world/cameras/<key>`` (siblings: a camera's pose never moves another), their paths
    ``world/trajectories/<key>``, their maps ``similarity/<key>/<class>``, ``coverage/<key>/<class>``."""

    camera: str  # the camera's name, as `info` prints it; "" for the one camera
    key: str = ""  # "": the single-camera paths

    @property
    def root(self) -> str:
        return f"{WORLD}/cameras/{self.key}" if self.key else CAMERA

    @property
    def image(self) -> str:
        return f"{self.root}/image"

    @property
    def rgb(self) -> str:
        return f"{self.image}/rgb"

    @property
    def depth(self) -> str:
        return f"{self.image}/depth"

    @property
    def segmentation(self) -> str:
        return f"{self.image}/segmentation"

    @property
    def points(self) -> str:
        return f"{self.root}/points"

    @property
    def trajectory(self) -> str:
        return f"{WORLD}/trajectories/{self.key}" if self.key else TRAJECTORY

    def similarity(self, name: str) -> str:
        return similarity_path(f"{self.key}/{name}" if self.key else name)

    def coverage(self, name: str) -> str:
        return coverage_path(f"{self.key}/{name}" if self.key else name)

    def titled(self, what: str) -> str:
        return f"{what}: {self.camera}" if self.key else what


def camera_entities(cameras: Sequence[str]) -> dict[str, CameraEntities]:
    """Each camera's paths: one camera the plain ones, several a unique key each
    (``annotations.camera_keys``: one path component, so no camera nests in another)."""

    if len(cameras) <= 1:
        return {name: CameraEntities(name) for name in cameras}
    return {name: CameraEntities(name, key) for name, key in camera_keys(cameras).items()}


def _similarity_views(class_names: Sequence[str], camera: CameraEntities | None = None) -> Any:
    import rerun.blueprint as rrb  # noqa: PLC0415

    camera = camera or CameraEntities("")
    views = [
        rrb.Spatial2DView(name=camera.titled(f"similarity: {name}"), origin=camera.similarity(name))
        for name in class_names
    ]
    if not views:
        return rrb.TextDocumentView(name="similarity: no classes", origin=PROVENANCE)
    title = camera.titled("similarity")
    if len(views) <= _GRID_CLASSES:
        return rrb.Grid(*views, name=title)
    return rrb.Tabs(*views, name=title, active_tab=0)


def _camera_3d_view(name: str, cameras: Sequence[CameraEntities] = ()) -> Any:
    """The world with the camera frustum, its path and its depth points; the depth and segmentation
    images are left out because Rerun would draw them as a second, colour-mapped cloud and a
    texture in the frustum."""
    import rerun.blueprint as rrb  # noqa: PLC0415

    left_out = [p for c in cameras or [CameraEntities("")] for p in (f"- {c.depth}", f"- {c.segmentation}")]
    return rrb.Spatial3DView(name=name, origin=WORLD, contents=[f"+ {WORLD}/**", *left_out])


def _per_camera(views: list[Any], name: str) -> Any:
    import rerun.blueprint as rrb  # noqa: PLC0415

    return views[0] if len(views) == 1 else rrb.Grid(*views, name=name)


def annotation_blueprint(class_names: Sequence[str], cameras: Sequence[CameraEntities] | None = None) -> Any:
    """An annotation run: colour with segmentation, depth beside it (never over it), the 3D camera
    view; below, a heat map per class, the coverage plot and the provenance. Several cameras: a
    colour and a depth view each (grids), one 3D view of all, a similarity tab per camera."""
    import rerun.blueprint as rrb  # noqa: PLC0415

    cams = list(cameras or [CameraEntities("")])
    colour = [
        rrb.Spatial2DView(
            name=c.titled("colour + segmentation"),
            origin=c.image,
            contents=["$origin/rgb", "$origin/segmentation"],
        )
        for c in cams
    ]
    depth = [
        rrb.Spatial2DView(name=c.titled("depth"), origin=c.image, contents=["$origin/depth"]) for c in cams
    ]
    three_d = "3D: camera, path, depth points" if len(cams) == 1 else "3D: cameras, paths, depth points"
    top = rrb.Horizontal(
        _per_camera(colour, "colour + segmentation"),
        _per_camera(depth, "depth"),
        _camera_3d_view(three_d, cams),
        column_shares=[1, 1, 1],
    )
    similarity = [_similarity_views(class_names, c) for c in cams]
    bottom = rrb.Horizontal(
        similarity[0] if len(cams) == 1 else rrb.Tabs(*similarity, name="similarity", active_tab=0),
        rrb.TimeSeriesView(name="coverage (% of pixels)", origin=COVERAGE),
        rrb.TextDocumentView(name="provenance", origin=PROVENANCE),
        column_shares=[2, 2, 1],
    )
    return rrb.Blueprint(
        rrb.Vertical(top, bottom, row_shares=[1, 1]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def map_blueprint(*, keyframes: bool, cameras: Sequence[CameraEntities] = ()) -> Any:
    """A voxel map: one 3D view with the colour layer shown and the feature-PCA and label layers
    hidden (one click on their eye in the blueprint tree); the keyframe image beside it when the
    recording has keyframes (``map`` has, ``query`` has not)."""
    import rerun.blueprint as rrb  # noqa: PLC0415

    hidden = rrb.EntityBehavior(visible=False)
    world = rrb.Spatial3DView(
        name="map: rgb (pca, labels hidden)",
        origin=WORLD,
        contents=[f"+ {WORLD}/**"],
        overrides={MAP_PCA: hidden, MAP_LABELS: hidden},
    )
    side: list[Any] = [rrb.TextDocumentView(name="provenance", origin=PROVENANCE)]
    if keyframes:
        views = [
            rrb.Spatial2DView(name=c.titled("keyframe"), origin=c.image, contents=["$origin/rgb"])
            for c in cameras or [CameraEntities("")]
        ]
        side.insert(0, _per_camera(views, "keyframes"))
    return rrb.Blueprint(
        rrb.Horizontal(world, rrb.Vertical(*side, row_shares=[2, 1][: len(side)]), column_shares=[3, 1]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )
