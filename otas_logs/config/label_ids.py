"""The values of uint8 label images, in one place.

OTAS label maps and the masks ``label`` writes use 0 for background and ``i + 1`` for class ``i``.
Ground truth marks pixels it does not label with :data:`IGNORE_ID`. Evaluation turns labels into
protocol class indices ``0..n-1``, with :data:`NO_CLASS_ID` for pixels no class claimed.
"""

from __future__ import annotations

__all__ = ["BACKGROUND_ID", "IGNORE_ID", "MAX_CLASSES", "NO_CLASS_ID"]

BACKGROUND_ID = 0
IGNORE_ID = 255  # no ground truth here: never scored, never a class
NO_CLASS_ID = 254  # a protocol class index: predicted none of the classes
MAX_CLASSES = 254  # classes 1..254 in a label map; 255 stays IGNORE_ID
