import sys
from pathlib import Path
from PIL import Image
from otas_logs.frames import FrameReader
from otas_logs.frames.options import ReaderOptions
for log in sorted(Path("logs").glob("*.mcap")):
    for f in FrameReader(log, ReaderOptions(depth_topic="", with_pose=False)):
        path = Path("images") / f"{log.stem}_{f.index}.png"
        path.parent.mkdir(exist_ok=True)
        Image.fromarray(f.rgb).save(path)
        print(path, f.rgb.shape, f.stamp_ns)
