"""otas-logs annotate's /otas/<class>/mask messages against the reference's masks of the same frames.

Exits 1 when a frame's masks differ in more than 0.1% of its pixels (measured: docs/reference-check.md)."""
import sys
from pathlib import Path
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

annotated, ref_dir, stem = sys.argv[1:]
diffs, worst = [], 0.0
with open(annotated, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    masks = [m for _, c, _, m in reader.iter_decoded_messages(topics=["/otas/gravel_road/mask"])]
for i, msg in enumerate(masks):
    ours = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width) > 0
    ref = np.load(Path(ref_dir) / f"{stem}_{i}.npz")["mask"].astype(bool)
    worst = max(worst, float((ours != ref).mean()))
    diffs.append(f"frame {i}: {int((ours != ref).sum())} of {ref.size} pixels differ ({ref.mean()*100:.1f}% inside)")
print(annotated, "|", "; ".join(diffs))
if not masks or worst > 1e-3:
    sys.exit(f"{annotated}: beyond tolerance ({len(masks)} masks, worst {worst * 100:.2f}% of pixels differ)")
