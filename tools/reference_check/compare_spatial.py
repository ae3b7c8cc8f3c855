"""otas-logs's OTAS Spatial (the library, --weights DIR) against the reference's saved map, voxel by voxel.

Usage (the project's environment): compare_spatial.py LOG REF.npz TOLERANCE [--preset NAME] [--set KEY=VALUE ...]
TOLERANCE "exact": at least 99% of voxels in common and of labels equal, similarity within 1e-4
on common voxels; exit 1 beyond it. "report": print only (the paper presets differ by design).
The map is the reference's rules as far as the presets allow them: k 24, C_r 12, scikit-learn
k-means, fp32, one window, min_bound grid, centroids (the reference's spatial JSON).
"""
import sys
from pathlib import Path

import numpy as np
import torch

from otas_logs.config import load_preset
from otas_logs.frames import FrameReader
from otas_logs.models.build import build_encoders
from otas_logs.models.runtime import Runtime
from otas_logs.models.weights import WeightsSource
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.spatial import OtasSpatial
from otas_logs.stages.voxel_scores import score_voxels

log, ref_path, tolerance, *rest = sys.argv[1:]
overrides = [rest[i + 1] for i in range(0, len(rest), 2) if rest[i] == "--set"]
name = next((rest[i + 1] for i in range(0, len(rest), 2) if rest[i] == "--preset"), "spatial")
torch.set_num_threads(2)
# spatial: the reference's JSON (k 24, C_r 12); tartanair: the paper's own 30 / 30 on both sides
base = ["alignment.clusters=24", "alignment.pca_components=12"] if name == "spatial" else []
base += ['alignment.kmeans="sklearn"', 'runtime.precision="fp32"', "spatial.window=0", 'spatial.voxel_origin="min_bound"']
preset = load_preset(name, [*base, *overrides])
encoders = build_encoders(preset, WeightsSource("dir", Path("weights").resolve()), Runtime(torch.device("cpu"), "fp32"))
prompts = PromptSet.from_config(preset.prompts, positive=("gravel road", "dirt path"), negative=("sky", "grass", "tree"))
with OtasSpatial(preset, encoders) as spatial:
    frames = list(FrameReader(Path(log)))
    for i in range(0, len(frames), preset.runtime.batch_size):
        spatial.add(frames[i : i + preset.runtime.batch_size])
    ours = spatial.finish()
similarity = score_voxels(ours.features, prompts, encoders.text).similarity[0].numpy()
ref = np.load(ref_path)
size = preset.spatial.voxel_size_m
ref_index = np.floor((ref["points"] - ref["min_bound"]) / size).astype(np.int64)  # centroids lie inside
ours_index = ours.indices.numpy()
key = lambda index: [tuple(row) for row in index.tolist()]  # noqa: E731
ref_of = {k: i for i, k in enumerate(key(ref_index))}
ours_of = {k: i for i, k in enumerate(key(ours_index))}
common = sorted(set(ref_of) & set(ours_of))
union = len(set(ref_of) | set(ours_of))
r = np.array([ref_of[k] for k in common]); o = np.array([ours_of[k] for k in common])
threshold = prompts.thresholds[0]
labels_equal = ((ref["similarity"][r] > threshold) == (similarity[o] > threshold)).mean()
point_diff = np.abs(ref["points"][r] - ours.points_m.numpy()[o]).max()
sim_diff = np.abs(ref["similarity"][r] - similarity[o]).max()
feature_diff = np.abs(ref["features"][r] - ours.features.numpy()[o]).max()
common_share = len(common) / union
print(f"{name} ({tolerance}) on {Path(log).name} {' '.join(overrides)}: reference {len(ref_of)} voxels ({int(ref['cells'])} cells), "
      f"ours {len(ours_of)}; in common {common_share * 100:.1f}% of all; labels equal {labels_equal * 100:.1f}% "
      f"of common; max diff: points {point_diff:.1e} m, vectors {feature_diff:.1e}, similarity {sim_diff:.1e}; "
      f"origin diff {np.abs(np.array(ours.origin_m) - ref['min_bound']).max():.1e} m")
if tolerance == "exact" and not (common_share >= 0.99 and labels_equal >= 0.99 and sim_diff <= 1e-4):
    sys.exit("beyond tolerance: needs >= 99% of voxels in common and of labels equal, similarity within 1e-4")
