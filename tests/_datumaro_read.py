"""Run with the datumaro venv's python (make test builds .venv-datumaro): import a dataset with
datumaro and save each item's masks per class, so a test can compare them with label's PNG masks.

Usage: python _datumaro_read.py PATH FORMAT OUT.npz; prints the items, class names and ids as JSON.
"""

import json
import sys

import numpy as np
from datumaro.components.annotation import AnnotationType
from datumaro.components.dataset import Dataset

path, fmt, out = sys.argv[1:4]
dataset = Dataset.import_from(path, fmt)
names = [c.name for c in dataset.categories()[AnnotationType.label]]
masks = {}
for item in dataset:
    for ann in item.annotations:
        if ann.type == AnnotationType.mask:
            key = f"{item.id}|{names[ann.label]}"
            mask = ann.image.astype(bool)
            masks[key] = masks[key] | mask if key in masks else mask
np.savez_compressed(out, **masks)
print(json.dumps({"items": len(dataset), "names": names, "ids": sorted(i.id for i in dataset)}))
