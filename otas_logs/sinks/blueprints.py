"""The layouts the Rerun recordings open with, and the entity paths they lay out.

Without a blueprint Rerun guesses: it draws depth over the colour image and shows one of a map's
three point layers. These pure functions build ``rerun.blueprint`` objects from what a recording
holds (class names, whether there are keyframes); the recordings save them as the file's default
blueprint. ``rerun`` is imported inside the functions: importing this module costs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = [
    "CAMERA",
    "COVERAGE",
    "DEPTH",
    "IMAGE",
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
    "annotation_blueprint",
    "coverage_path",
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


def similarity_path(name: str) -> str:
    return f"{SIMILARITY}/{name}"


def coverage_path(name: str) -> str:
    return f"{COVERAGE}/{name}"


def _similarity_views(class_names: Sequence[str]) -> Any:
    import rerun.blueprint as rrb  # noqa: PLC0415

    views = [
        rrb.Spatial2DView(name=f"similarity: {name}", origin=similarity_path(name)) for name in class_names
    ]
    if not views:
        return rrb.TextDocumentView(name="similarity: no classes", origin=PROVENANCE)
    if len(views) <= _GRID_CLASSES:
        return rrb.Grid(*views, name="similarity")
    return rrb.Tabs(*views, name="similarity", active_tab=0)


def _camera_3d_view(name: str) -> Any:
    """The world with the camera frustum, its path and its depth points; the depth and segmentation
    images are left out because Rerun would draw them as a second, colour-mapped cloud and a
    texture in the frustum."""
    import rerun.blueprint as rrb  # noqa: PLC0415

    return rrb.Spatial3DView(
        name=name,
        origin=WORLD,
        contents=[f"+ {WORLD}/**", f"- {DEPTH}", f"- {SEGMENTATION}"],
    )


def annotation_blueprint(class_names: Sequence[str]) -> Any:
    """An annotation run: colour with segmentation, depth beside it (never over it), the 3D camera
    view; below, a heat map per class, the coverage plot and the provenance."""
    import rerun.blueprint as rrb  # noqa: PLC0415

    top = rrb.Horizontal(
        rrb.Spatial2DView(
            name="colour + segmentation", origin=IMAGE, contents=["$origin/rgb", "$origin/segmentation"]
        ),
        rrb.Spatial2DView(name="depth", origin=IMAGE, contents=["$origin/depth"]),
        _camera_3d_view("3D: camera, path, depth points"),
        column_shares=[1, 1, 1],
    )
    bottom = rrb.Horizontal(
        _similarity_views(class_names),
        rrb.TimeSeriesView(name="coverage (% of pixels)", origin=COVERAGE),
        rrb.TextDocumentView(name="provenance", origin=PROVENANCE),
        column_shares=[2, 2, 1],
    )
    return rrb.Blueprint(
        rrb.Vertical(top, bottom, row_shares=[1, 1]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def map_blueprint(*, keyframes: bool) -> Any:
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
        side.insert(0, rrb.Spatial2DView(name="keyframe", origin=IMAGE, contents=["$origin/rgb"]))
    return rrb.Blueprint(
        rrb.Horizontal(world, rrb.Vertical(*side, row_shares=[2, 1][: len(side)]), column_shares=[3, 1]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )
