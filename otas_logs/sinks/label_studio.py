"""``label --format labelstudio``: a log's masks as Label Studio pre-annotations, for correction there.

``label_studio/<log>.json`` is a list of tasks, one per labelled frame: ``data.image`` is the image
served by Label Studio's local storage (``/data/local-files/?d=images/<log>/<stamp>.jpg``: start Label
Studio with ``LOCAL_FILES_SERVING_ENABLED=true`` and ``LOCAL_FILES_DOCUMENT_ROOT`` the dataset folder),
and one prediction holds a ``brushlabels`` result per class present, its mask in Label Studio's brush
RLE (encoded by label-studio-converter, the library Label Studio's own converters use). The
project's labeling config, a ``BrushLabels`` control with the classes and their colours, is
``label_studio.xml`` at the top of the dataset.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from xml.etree import ElementTree

import numpy as np

from otas_logs.errors import UsageError
from otas_logs.stages.prompting import PromptSet

__all__ = ["FROM_NAME", "TO_NAME", "LabelStudioTasks", "labeling_config"]

FROM_NAME, TO_NAME = "label", "image"  # the control and object names the config and results share
_IMAGE_URL = "/data/local-files/?d="


def _mask2rle() -> Callable[[np.ndarray], list[int]]:
    try:
        from label_studio_converter.brush import mask2rle  # noqa: PLC0415
    except ImportError as err:
        raise UsageError(
            "`formats` labelstudio needs label-studio-converter: pip install 'otas-logs[labelstudio]'"
        ) from err
    return mask2rle


def labeling_config(prompts: PromptSet) -> str:
    """The project's labeling config: the image and a brush with the classes."""
    view = ElementTree.Element("View")
    ElementTree.SubElement(view, "Image", {"name": TO_NAME, "value": "$image", "zoom": "true"})
    brush = ElementTree.SubElement(view, "BrushLabels", {"name": FROM_NAME, "toName": TO_NAME})
    for c in prompts.classes:
        colour = "#" + "".join(f"{v:02x}" for v in c.color)
        ElementTree.SubElement(brush, "Label", {"value": c.name, "background": colour})
    ElementTree.indent(view)
    return ElementTree.tostring(view, encoding="unicode") + "\n"


class LabelStudioTasks:
    """The tasks of one log, one per frame, written with :meth:`text` when the log is done."""

    def __init__(self, prompts: PromptSet, model_version: str) -> None:
        self.prompts, self.model_version = prompts, model_version
        self.encode = _mask2rle()
        self.tasks: list[dict] = []

    def add(self, image_path: str, labels: np.ndarray, stamp_ns: int, camera: str) -> None:
        height, width = labels.shape
        results = []
        for i, c in enumerate(self.prompts.classes):
            binary = labels == i + 1
            if not binary.any():
                continue
            rle = self.encode(binary.astype(np.uint8) * np.uint8(255))
            results.append(
                {
                    "id": f"{len(self.tasks)}-{i}",
                    "from_name": FROM_NAME,
                    "to_name": TO_NAME,
                    "type": "brushlabels",
                    "original_width": width,
                    "original_height": height,
                    "image_rotation": 0,
                    "value": {"format": "rle", "rle": [int(v) for v in rle], "brushlabels": [c.name]},
                }
            )
        self.tasks.append(
            {
                "data": {"image": _IMAGE_URL + image_path, "stamp_ns": stamp_ns, "camera": camera},
                "predictions": [{"model_version": self.model_version, "result": results}],
            }
        )

    def text(self) -> str:
        return json.dumps(self.tasks)
