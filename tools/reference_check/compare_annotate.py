"""otas-logs annotate's /otas/<class>/mask messages against the reference's masks of the same frames."""
import sys
from pathlib import Path
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

annotated, ref_dir, stem = sys.argv[1:]
diffs = []
with open(annotated, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    masks = [m for _, c, _, m in reader.iter_decoded_messages(topics=["/otas/gravel_road/mask"])]
for i, msg in enumerate(masks):
    ours = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.width) > 0
    ref = np.load(Path(ref_dir) / f"{stem}_{i}.npz")["mask"].astype(bool)
    diffs.append(f"frame {i}: {int((ours != ref).sum())} of {ref.size} pixels differ ({ref.mean()*100:.1f}% inside)")
print(annotated, "|", "; ".join(diffs))
