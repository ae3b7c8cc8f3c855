"""The keyframes of a sample drive as the reference's Spatial pipeline takes them: PNG colour, and per
frame the reader's depth (metres, float32), intrinsics (fu, fv, cu, cv) and world_from_camera (4x4).

Usage (the project's environment): export_keyframes.py LOG OUT_DIR
"""
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from otas_logs.frames import FrameReader

log, out = Path(sys.argv[1]), Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
for f in FrameReader(log):
    if f.depth_m is None or f.world_from_camera is None:
        sys.exit(f"{log}: frame {f.index} has no depth or pose")
    k = f.intrinsics.k
    Image.fromarray(f.rgb).save(out / f"{f.index:03d}.png")
    np.savez(
        out / f"{f.index:03d}.npz",
        depth_m=f.depth_m.astype(np.float32),
        fu_fv_cu_cv=np.array([k[0, 0], k[1, 1], k[0, 2], k[1, 2]]),
        world_from_camera=f.world_from_camera.astype(np.float64),
    )
print(out, len(list(out.glob("*.png"))), "keyframes")
