"""Run the reference's OTAS Spatial (github SimonSchwaiger/otas, HEAD) on exported keyframes; save its map.

Usage (the reference's src/ on PYTHONPATH, in the scratch environment, with Open3D):
run_ref_spatial.py CONFIG.json KEYFRAME_DIR OUT.npz
"""
import os, sys
from pathlib import Path
import numpy as np

config_path, frames_dir, out = sys.argv[1:]
os.environ["OTAS_CONFIG_PATH"] = config_path
import torch
import packaging.version  # the vendored clip.py uses it without importing it
torch.set_num_threads(2)
from PIL import Image
from scipy.spatial.transform import Rotation
import model as ref  # noqa: E402  (src/ on PYTHONPATH)
import vision_utils  # noqa: E402

featurizer = getattr(vision_utils, "featurizer", vision_utils)
POS, NEG = ["gravel road", "dirt path"], ["sky", "grass", "tree"]
imgs, depths, poses, intrinsics = [], [], [], []
for png in sorted(Path(frames_dir).glob("*.png")):
    data = np.load(png.with_suffix(".npz"))
    imgs.append(Image.open(png).convert("RGB"))
    depths.append(data["depth_m"])
    t = data["world_from_camera"]
    poses.append([*t[:3, 3], *Rotation.from_matrix(t[:3, :3]).as_quat()])  # x y z qx qy qz qw
    intrinsics.append(data["fu_fv_cu_cv"])
spatial = ref.otas_spatial(ref.config)
with torch.no_grad():
    embedded = spatial.batch_embed_rgbd(imgs, depths, poses, intrinsics)
    pooled, labels, valid = spatial.batch_pool_embeddings(*embedded)
    cloud, voxel_features, _ = spatial.batch_voxelise(pooled, embedded[2], valid)
    similarity = spatial.similarity(voxel_features, POS, NEG).numpy()
points = np.asarray(cloud.points)
keypoints = embedded[2][valid].numpy()
np.savez(out, points=points, features=voxel_features.numpy(), similarity=similarity,
         min_bound=keypoints.min(0), cells=int(valid.sum()), labels=labels.numpy())
print(out, points.shape, "voxels from", int(valid.sum()), "cells", flush=True)
