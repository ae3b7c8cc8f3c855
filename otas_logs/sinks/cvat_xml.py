"""``label --format cvat``: a log's masks as a "CVAT for images 1.1" XML file, for correction in CVAT.

One ``<image>`` per labelled frame (its ``name`` the image's path in the dataset), one ``<mask>``
per class present in it: CVAT's mask RLE, run lengths over the mask's bounding box in row-major
order starting with a run of background (holes kept, nothing dropped). The ``<meta>`` lists the
classes as mask labels with their colours, so an import into a CVAT task creates them.
"""

from __future__ import annotations

from xml.etree import ElementTree

import numpy as np

from otas_logs.stages.prompting import PromptSet

__all__ = ["CvatXml", "mask_rle"]


def mask_rle(binary: np.ndarray) -> tuple[list[int], tuple[int, int, int, int]]:
    """A non-empty (H, W) bool mask -> (runs, (left, top, width, height)) of its bounding box."""
    rows, cols = np.flatnonzero(binary.any(axis=1)), np.flatnonzero(binary.any(axis=0))
    top, left = int(rows[0]), int(cols[0])
    height, width = int(rows[-1]) - top + 1, int(cols[-1]) - left + 1
    flat = binary[top : top + height, left : left + width].reshape(-1).astype(np.int8)
    changes = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], changes, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat[0]:  # runs start with background
        runs = [0, *runs]
    return runs, (left, top, width, height)


class CvatXml:
    """The images and masks of one log, written with :meth:`text` when the log is done."""

    def __init__(self, prompts: PromptSet, name: str) -> None:
        self.prompts, self.name = prompts, name
        self.root = ElementTree.Element("annotations")
        ElementTree.SubElement(self.root, "version").text = "1.1"
        self._meta = ElementTree.SubElement(self.root, "meta")
        self.images = 0

    def add(self, image_path: str, labels: np.ndarray) -> None:
        height, width = labels.shape
        image = ElementTree.SubElement(
            self.root,
            "image",
            {"id": str(self.images), "name": image_path, "width": str(width), "height": str(height)},
        )
        self.images += 1
        for i, c in enumerate(self.prompts.classes):
            binary = labels == i + 1
            if not binary.any():
                continue
            runs, (left, top, w, h) = mask_rle(binary)
            attributes = {
                "label": c.name, "source": "auto", "occluded": "0", "z_order": "0",
                "rle": ", ".join(map(str, runs)),
                "left": str(left), "top": str(top), "width": str(w), "height": str(h),
            }  # fmt: skip
            ElementTree.SubElement(image, "mask", attributes)

    def text(self) -> str:
        task = ElementTree.SubElement(self._meta, "task")
        ElementTree.SubElement(task, "name").text = self.name
        ElementTree.SubElement(task, "size").text = str(self.images)
        ElementTree.SubElement(task, "mode").text = "annotation"
        labels = ElementTree.SubElement(task, "labels")
        for c in self.prompts.classes:
            label = ElementTree.SubElement(labels, "label")
            ElementTree.SubElement(label, "name").text = c.name
            ElementTree.SubElement(label, "color").text = "#" + "".join(f"{v:02x}" for v in c.color)
            ElementTree.SubElement(label, "type").text = "mask"
            ElementTree.SubElement(label, "attributes")
        ElementTree.indent(self.root)
        return (
            '<?xml version="1.0" encoding="utf-8"?>\n'
            + ElementTree.tostring(self.root, encoding="unicode")
            + "\n"
        )
