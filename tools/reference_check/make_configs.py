"""Reference config files (OTAS_CONFIG_PATH) for the compared presets: the weights made by
make_weights.py, fp32 (no autocast), no compilation, CPU; spatial (Open3D) only for OTAS Spatial."""
import json
import sys
from pathlib import Path

src, weights = Path(sys.argv[1]), Path(sys.argv[2]).resolve()
spatial = {"enable_spatial": True, "spatial_device": "cpu"}  # the spatial JSON's k 24, C_r 12 as they are
# orfd: the Small JSON with the paper's ORFD k = C_r = 4; tartanair: the spatial JSON with the paper's
# TartanAir k = C_r = 30 and 150 m depth (the reference has no JSON for either)
tartanair = {**spatial, "n_clusters": 30, "n_components": 30, "spatial_max_depth": 150}
# large with SAM 2.1-L; rellis: d = 64 from DINO's 16 x 16 (scale 4), k = C_r = 24 (CLIP at 224 px:
# the reference cannot run the paper's 1024 px CLIP)
large_sam = {"sam2_model_path": str(weights / "sam2.1_hiera_large.pt"), "sam2_model_config": "configs/sam2.1/sam2.1_hiera_l.yaml"}
rellis = {"dino_scale_factor": 4, "shared_feat_resolution": 64, "n_clusters": 24, "n_components": 24}
runs = (("small", False, {}), ("small", True, {}), ("large", False, {}), ("large", True, large_sam),
        ("spatial", False, spatial), ("orfd", False, {"n_clusters": 4, "n_components": 4}),
        ("tartanair", False, tartanair), ("rellis", False, rellis))
for preset, refine, extra in runs:
    json_name = {"orfd": "small", "tartanair": "spatial", "rellis": "small"}.get(preset, preset)
    config = json.loads((src / "model_config" / f"OTAS_{json_name}.json").read_text())
    config.update(extra)
    config.update(
        {
            "dinov2_model_path": str(weights / "dinov2_vits14_reg4_pretrain.pth"),
            "clip_model_path": str(weights / "ViT-B-16.pt"),
            "sam2_model_path": str(weights / "sam2.1_hiera_tiny.pt"),
            "sam2_model_config": "configs/sam2.1/sam2.1_hiera_t.yaml",
            "n_clusters": {"small": 24, "large": 4}.get(preset, config.get("n_clusters")),  # 6aec2d4's small JSON had 12 / 24
            "n_components": {"small": 12, "large": 4}.get(preset, config.get("n_components")),
            "enable_spatial": False,
            "enable_amp_autocast": False,
            "enable_model_compilation": False,
            "enable_mask_refinement": refine,
            "dinov2_device": "cpu",
            "clip_device": "cpu",
            "sam2_device": "cpu",
        }
    )
    config.update(extra)  # after the shared settings: spatial switches Open3D back on
    name = f"cfg_{preset}_{'refine' if refine else 'norefine'}.json"
    Path(name).write_text(json.dumps(config, indent=1))
    print(name)
