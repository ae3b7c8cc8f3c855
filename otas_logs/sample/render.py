"""Rendering the sample scene: colour, metric z-depth and per-pixel class ids.

Materials are procedural noise anchored to world positions, lit by a fixed sun with ambient
light and faded into haze with distance, so the same surface looks the same from every frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from otas_logs.geometry.camera import CameraIntrinsics, pixel_rays
from otas_logs.sample.exact import dot, norm, transform
from otas_logs.sample.noise import fbm
from otas_logs.sample.raycast import Hits, Surface, cast_rays
from otas_logs.sample.scene import GRASS, ROAD, ROCK, SKY, TREE, WATER, Scene

__all__ = ["RenderedView", "classify", "render_view"]

_SUN = np.array([0.3, -0.4, 0.85]) / norm(np.array([0.3, -0.4, 0.85]))
_HORIZON = np.array([0.80, 0.86, 0.92])
_ZENITH = np.array([0.30, 0.50, 0.82])


@dataclass(frozen=True)
class RenderedView:
    """One rendered view. ``depth_m`` is z-depth (inf where nothing was hit); ``rgb`` may be None."""

    depth_m: np.ndarray  # (H, W) float64
    class_id: np.ndarray  # (H, W) uint8
    rgb: np.ndarray | None  # (H, W, 3) uint8


def render_view(
    scene: Scene,
    world_from_camera: np.ndarray,
    intrinsics: CameraIntrinsics,
    *,
    with_color: bool = True,
    sensor_noise_seed: int | None = None,
) -> RenderedView:
    """Ray-cast the scene from ``world_from_camera`` (4x4, optical frame)."""
    rays = pixel_rays(intrinsics)
    hits = cast_rays(scene, world_from_camera, rays, intrinsics)
    class_id = _classify(scene, hits)
    rgb = None
    if with_color:
        dirs = transform(rays, world_from_camera[:3, :3])
        rgb = _shade(
            scene, hits, class_id, dirs, origin=world_from_camera[:3, 3], noise_seed=sensor_noise_seed
        )
    return RenderedView(depth_m=hits.depth_m, class_id=class_id, rgb=rgb)


def road_edge_offset_m(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Half width of the road at ground points (N, 3): a ragged edge, fixed in the world."""
    wobble = fbm(points * np.array([1.0, 1.0, 0.0]), scene.seed + 11, scale_m=1.2, octaves=2)
    return scene.road.half_width_m + 0.3 * (wobble - 0.5)


def _classify(scene: Scene, hits: Hits) -> np.ndarray:
    return classify(scene, hits.surface, hits.points_world)


def classify(scene: Scene, surface: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """Class ids of hits (any shape): their surface codes and world points (shape + (3,))."""
    class_id = np.full(surface.shape, SKY, dtype=np.uint8)
    class_id[(surface == Surface.TRUNK) | (surface == Surface.CANOPY)] = TREE
    class_id[surface == Surface.ROCK] = ROCK
    ground = surface == Surface.GROUND
    p = points_world[ground]
    lateral = np.abs(scene.road.lateral_offset_m(p[:, 0], p[:, 1]))
    ground_class = np.where(lateral < road_edge_offset_m(scene, p), ROAD, GRASS).astype(np.uint8)
    for puddle in scene.puddles:
        inside = ((p[:, 0] - puddle.x_m) / puddle.radius_x_m) ** 2 + (
            (p[:, 1] - puddle.y_m) / puddle.radius_y_m
        ) ** 2
        ground_class[inside < 1.0] = WATER
    class_id[ground] = ground_class
    return class_id


def _shade(
    scene: Scene,
    hits: Hits,
    class_id: np.ndarray,
    dirs: np.ndarray,
    *,
    origin: np.ndarray,
    noise_seed: int | None,
) -> np.ndarray:
    h, w = class_id.shape
    color = np.zeros((h, w, 3))
    unit_dirs = dirs / norm(dirs)[..., None]
    sky = class_id == SKY
    color[sky] = _sky_color(scene, unit_dirs[sky], origin)
    lit = ~sky
    points, normals = hits.points_world[lit], hits.normal_world[lit]
    albedo = np.zeros((len(points), 3))
    classes, surfaces = class_id[lit], hits.surface[lit]
    for cls, material in _MATERIALS.items():
        sel = classes == cls
        if np.any(sel):
            albedo[sel] = material(scene, points[sel], surfaces[sel])
    water = classes == WATER
    diffuse = 0.45 + 0.7 * np.clip(dot(normals, _SUN), 0.0, None)
    shaded = albedo * diffuse[:, None]
    if np.any(water):  # puddles mirror the sky
        mirrored = unit_dirs[lit][water] * np.array([1.0, 1.0, -1.0])
        shaded[water] = 0.45 * shaded[water] + 0.55 * _sky_color(scene, mirrored, origin)
    distance = norm(points - origin)
    haze = 1.0 - np.exp(-distance / 450.0)
    color[lit] = shaded * (1 - haze[:, None]) + _HORIZON * haze[:, None]
    if noise_seed is not None:
        color += np.random.default_rng(noise_seed).normal(0.0, 1.5 / 255.0, color.shape)
    return np.clip(np.round(color * 255.0), 0, 255).astype(np.uint8)


def _sky_color(scene: Scene, unit_dirs: np.ndarray, origin: np.ndarray) -> np.ndarray:
    elevation = np.clip(unit_dirs[:, 2], 0.0, 1.0)
    base = _HORIZON + (_ZENITH - _HORIZON) * np.sqrt(elevation)[:, None]
    # clouds: noise on a layer 400 m up, so they drift across the image as the camera turns
    up = np.maximum(unit_dirs[:, 2], 0.02)
    layer = origin + unit_dirs * (400.0 / up)[:, None]
    cloud = fbm(layer * np.array([1.0, 1.0, 0.0]), scene.seed + 29, scale_m=180.0, octaves=4)
    cover = np.clip((cloud - 0.5) * 3.0, 0.0, 1.0) * np.clip(elevation * 8.0, 0.0, 1.0)
    return base * (1 - cover[:, None]) + np.array([0.95, 0.95, 0.97]) * cover[:, None]


def _gravel(scene: Scene, p: np.ndarray, _surface: np.ndarray) -> np.ndarray:
    grain = fbm(p, scene.seed + 1, scale_m=0.08, octaves=3)
    patch = fbm(p, scene.seed + 2, scale_m=1.5, octaves=2)
    tone = (0.65 + 0.7 * grain) * (0.85 + 0.3 * patch)
    return np.array([0.50, 0.46, 0.40]) * tone[:, None]


def _grass(scene: Scene, p: np.ndarray, _surface: np.ndarray) -> np.ndarray:
    blades = fbm(p, scene.seed + 3, scale_m=0.06, octaves=2)
    dry = fbm(p, scene.seed + 4, scale_m=3.0, octaves=2)[:, None]
    base = np.array([0.22, 0.42, 0.13]) * (1 - dry) + np.array([0.42, 0.44, 0.20]) * dry
    return base * (0.55 + 0.9 * blades)[:, None]


def _tree(scene: Scene, p: np.ndarray, surface: np.ndarray) -> np.ndarray:
    out = np.empty((len(p), 3))
    bark = surface == Surface.TRUNK
    streaks = fbm(p[bark] * np.array([1.0, 1.0, 0.12]), scene.seed + 5, scale_m=0.05, octaves=2)
    out[bark] = np.array([0.33, 0.23, 0.15]) * (0.55 + 0.8 * streaks)[:, None]
    leaves = fbm(p[~bark], scene.seed + 6, scale_m=0.3, octaves=3)
    out[~bark] = np.array([0.10, 0.30, 0.08]) * (0.35 + 1.1 * leaves)[:, None]
    return out


def _rock(scene: Scene, p: np.ndarray, _surface: np.ndarray) -> np.ndarray:
    tone = fbm(p, scene.seed + 7, scale_m=0.15, octaves=3)
    return np.array([0.46, 0.45, 0.43]) * (0.6 + 0.6 * tone)[:, None]


def _water(scene: Scene, p: np.ndarray, _surface: np.ndarray) -> np.ndarray:
    ripple = fbm(p, scene.seed + 8, scale_m=0.4, octaves=2)
    return np.array([0.16, 0.22, 0.28]) * (0.85 + 0.3 * ripple)[:, None]


_MATERIALS = {ROAD: _gravel, GRASS: _grass, TREE: _tree, ROCK: _rock, WATER: _water}
