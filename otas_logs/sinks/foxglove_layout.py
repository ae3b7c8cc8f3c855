"""A Foxglove layout for an annotated log: ``annotate --foxglove-layout PATH``.

The panel defaults come from the packaged ``foxglove_layout.json`` template; this module fills in
the run's topics: the overlay, one mask panel per class, the input's colour and depth images, and a
3D panel following the camera frame through TF. With several cameras each camera has its own image
panels (titles name the camera) and the 3D panel shows every camera's images. The file is
Foxglove's layout export format:
``configById`` (panel id ``Type!id`` -> config), ``layout`` (the mosaic tree of those ids),
``globalVariables``, ``userNodes``, ``linkedGlobalVariables`` and ``playbackConfig``.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any

from otas_logs.formats.annotated import AnnotationTopics

__all__ = ["LayoutTopics", "foxglove_layout", "layout_text", "mosaic_leaves"]

_TEMPLATE = "foxglove_layout.json"


@dataclass(frozen=True)
class LayoutTopics:
    """The topics of one annotated log a layout shows (None: the log does not have it)."""

    annotations: AnnotationTopics
    rgb: str
    depth: str | None
    camera_info: str | None
    camera_frame: str | None  # the frame the 3D panel follows; None: Foxglove's default
    camera: str = ""  # the camera's name, in the panel titles when a layout shows several


def _template() -> dict[str, Any]:
    text = resources.files("otas_logs.sinks").joinpath(_TEMPLATE).read_text(encoding="utf-8")
    return json.loads(text)


def _image_panel(defaults: dict[str, Any], topic: str, title: str, calibration: str | None) -> dict:
    config = copy.deepcopy(defaults)
    config["imageMode"]["imageTopic"] = topic
    config["imageMode"]["calibrationTopic"] = calibration or ""
    config["title"] = title
    return config


def _three_d_panel(defaults: dict[str, Any], cameras: Sequence[LayoutTopics], scans: Sequence[str]) -> dict:
    config = copy.deepcopy(defaults)
    follow = cameras[0].camera_frame  # several cameras: the first one's frame
    if follow:
        config["followTf"] = follow
    else:
        del config["followTf"]
    shown: list[str] = []
    for topics in cameras:
        shown.append(topics.annotations.overlay if topics.annotations.class_names else topics.rgb)
        # an image is drawn in 3D on its camera's frustum, which needs the calibration
        if topics.camera_info:
            shown.append(topics.camera_info)
    config["topics"] = {t: {"visible": True} for t in shown}
    for topic in scans:  # labelled scans coloured by their label field
        config["topics"][topic] = {"visible": True, "colorField": "label", "colorMode": "colormap"}
        config["topics"][topic] |= {"colorMap": "turbo", "pointSize": 3}
    config["title"] = "3D (camera frame)"
    return config


def _mosaic(ids: list[str], direction: str = "row") -> str | dict[str, Any]:
    """A balanced mosaic tree of ``ids``: halves split alternately by row and by column."""
    if len(ids) == 1:
        return ids[0]
    half = (len(ids) + 1) // 2
    turn = "column" if direction == "row" else "row"
    return {
        "first": _mosaic(ids[:half], turn),
        "second": _mosaic(ids[half:], turn),
        "direction": direction,
        "splitPercentage": round(100 * half / len(ids), 2),
    }


def mosaic_leaves(node: str | dict[str, Any]) -> list[str]:
    """The panel ids a mosaic tree names, left to right."""
    if isinstance(node, str):
        return [node]
    return mosaic_leaves(node["first"]) + mosaic_leaves(node["second"])


def _images(topics: LayoutTopics, several: bool) -> list[tuple[str, str, str | None]]:
    """(topic, title, calibration topic) of one camera's image panels."""
    a = topics.annotations
    images: list[tuple[str, str]] = []
    if a.class_names:
        images.append((a.overlay, "OTAS overlay"))
    images.append((topics.rgb, "colour image"))
    if topics.depth:
        images.append((topics.depth, "depth"))
    images += [(a.mask(name), f"mask: {name}") for name in a.class_names]
    return [
        (
            topic,
            f"{topics.camera}: {title}" if several else title,
            topics.camera_info if topic != topics.depth else None,
        )
        for topic, title in images
    ]


def foxglove_layout(
    cameras: LayoutTopics | Sequence[LayoutTopics], scans: Sequence[str] = ()
) -> dict[str, Any]:
    """The layout as a JSON-ready dict: 3D on the left (with the labelled scans of ``scans``
    coloured by class), the image panels in a grid on the right (with several cameras, one group of
    panels per camera)."""
    cams = [cameras] if isinstance(cameras, LayoutTopics) else list(cameras)
    template = _template()
    image = template["panels"]["Image"]
    images = [panel for topics in cams for panel in _images(topics, len(cams) > 1)]
    config: dict[str, Any] = {"3D!otas3d": _three_d_panel(template["panels"]["3D"], cams, scans)}
    for i, (topic, title, calibration) in enumerate(images):
        config[f"Image!otas{i}"] = _image_panel(image, topic, title, calibration)
    image_ids = [k for k in config if k.startswith("Image!")]
    return {
        "configById": config,
        "globalVariables": template["globalVariables"],
        "userNodes": template["userNodes"],
        "linkedGlobalVariables": template["linkedGlobalVariables"],
        "playbackConfig": template["playbackConfig"],
        "layout": {
            "first": "3D!otas3d",
            "second": _mosaic(image_ids),
            "direction": "row",
            "splitPercentage": 40,
        },
    }


def layout_text(cameras: LayoutTopics | Sequence[LayoutTopics], scans: Sequence[str] = ()) -> str:
    return json.dumps(foxglove_layout(cameras, scans), indent=2) + "\n"
