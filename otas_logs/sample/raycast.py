"""Vectorised ray casting against the sample scene's primitives (numpy).

Rays are given per pixel with z = 1 in the camera frame, so the ray parameter of a hit equals its
z-depth. Each primitive is tested only on the pixel rectangle its bounding box projects to.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.sample.exact import dot, norm, transform
from otas_logs.sample.scene import Scene

__all__ = ["MAX_DISTANCE_M", "Hits", "RayTest", "Surface", "cast_rays", "primitives"]

MAX_DISTANCE_M = 2000.0  # ground hits beyond this count as sky (the horizon)
_CULL_DISTANCE_M = 150.0  # primitives farther than this from the camera are skipped
_EPS = 1e-9

# A primitive's ray test: (origin, dirs) -> (ray parameter of the hit or inf, surface normal).
RayTest = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class Surface:
    """Codes of the surface each ray hit first."""

    NONE = 0
    GROUND = 1
    TRUNK = 2
    CANOPY = 3
    ROCK = 4


@dataclass(frozen=True)
class Hits:
    """Nearest hit per pixel: ray parameter (= z-depth, inf if none), surface code, world normal."""

    depth_m: np.ndarray  # (H, W) float64
    surface: np.ndarray  # (H, W) uint8
    normal_world: np.ndarray  # (H, W, 3) float64
    points_world: np.ndarray  # (H, W, 3) float64, undefined where surface == NONE


def cast_rays(
    scene: Scene, world_from_camera: np.ndarray, rays_camera: np.ndarray, intrinsics: CameraIntrinsics
) -> Hits:
    """First hits of the pixel rays ``rays_camera`` (H, W, 3) cast from the camera pose."""
    rotation, origin = world_from_camera[:3, :3], world_from_camera[:3, 3]
    dirs = transform(rays_camera, rotation)
    h, w = rays_camera.shape[:2]
    depth = np.full((h, w), np.inf)
    surface = np.zeros((h, w), dtype=np.uint8)
    normal = np.zeros((h, w, 3))

    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(dirs[..., 2] < -_EPS, -origin[2] / dirs[..., 2], np.inf)
    hit = (t_ground > 0) & (t_ground < MAX_DISTANCE_M)
    depth[hit] = t_ground[hit]
    surface[hit] = Surface.GROUND
    normal[hit] = (0.0, 0.0, 1.0)

    camera_from_world = np.linalg.inv(world_from_camera)
    for lo, hi, code, test in primitives(scene, origin):
        rect = _screen_rect(lo, hi, camera_from_world, intrinsics)
        if rect is None:
            continue
        rows, cols = slice(rect[0], rect[1]), slice(rect[2], rect[3])
        t, n = test(origin, dirs[rows, cols])
        closer = t < depth[rows, cols]
        depth[rows, cols][closer] = t[closer]
        surface[rows, cols][closer] = code
        normal[rows, cols][closer] = n[closer]
    points = origin + dirs * np.where(np.isfinite(depth), depth, 0.0)[..., None]
    return Hits(depth, surface, normal, points)


def primitives(scene: Scene, origin: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray, int, RayTest]]:
    """Each tree trunk, canopy and rock near ``origin``: its box corners, surface code and ray test
    (a test takes one origin, or one per ray)."""
    for tree in scene.trees:
        if np.hypot(tree.x_m - origin[0], tree.y_m - origin[1]) > _CULL_DISTANCE_M:
            continue
        r, top = tree.trunk_radius_m, tree.trunk_height_m
        yield (
            np.array([tree.x_m - r, tree.y_m - r, 0.0]),
            np.array([tree.x_m + r, tree.y_m + r, top]),
            Surface.TRUNK,
            _cylinder_test(tree.x_m, tree.y_m, r, top),
        )
        c = tree.canopy_radius_m
        centre = np.array([tree.x_m, tree.y_m, top])
        yield centre - c, centre + c, Surface.CANOPY, _ellipsoid_test(centre, np.full(3, c))
    for rock in scene.rocks:
        centre, radii = np.array(rock.centre_m), np.array(rock.radii_m)
        if np.hypot(*(centre[:2] - origin[:2])) > _CULL_DISTANCE_M:
            continue
        yield centre - radii, centre + radii, Surface.ROCK, _ellipsoid_test(centre, radii)


def _ellipsoid_test(centre: np.ndarray, radii: np.ndarray) -> RayTest:
    def test(origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        oc = (origin - centre) / radii
        d = dirs / radii
        a = dot(d, d)
        b = 2.0 * dot(d, oc)
        c = dot(oc, oc) - 1.0
        disc = b * b - 4.0 * a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / (2.0 * a)
        t = np.where((disc > 0) & (t > _EPS), t, np.inf)
        p = origin + dirs * np.where(np.isfinite(t), t, 0.0)[..., None]
        n = (p - centre) / radii**2
        n /= np.maximum(norm(n)[..., None], _EPS)
        return t, n

    return test


def _cylinder_test(x_m: float, y_m: float, radius_m: float, height_m: float) -> RayTest:
    def test(origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ox, oy = origin[..., 0] - x_m, origin[..., 1] - y_m
        dx, dy = dirs[..., 0], dirs[..., 1]
        a = dx * dx + dy * dy
        b = 2.0 * (ox * dx + oy * dy)
        c = ox * ox + oy * oy - radius_m * radius_m
        disc = b * b - 4.0 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / (2.0 * a)
        z = origin[..., 2] + t * dirs[..., 2]
        t = np.where((disc > 0) & (t > _EPS) & (z >= 0.0) & (z <= height_m), t, np.inf)
        t_hit = np.where(np.isfinite(t), t, 0.0)
        n = np.zeros(dirs.shape)
        n[..., 0] = ox + t_hit * dx
        n[..., 1] = oy + t_hit * dy
        n /= np.maximum(norm(n)[..., None], _EPS)
        return t, n

    return test


def _screen_rect(
    lo: np.ndarray, hi: np.ndarray, camera_from_world: np.ndarray, intrinsics: CameraIntrinsics
) -> tuple[int, int, int, int] | None:
    """Pixel rows/cols (r0, r1, c0, c1) covering a world box, or None if it is behind the camera."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    cam = transform(corners, camera_from_world[:3, :3]) + camera_from_world[:3, 3]
    if np.all(cam[:, 2] <= 0):
        return None
    if np.any(cam[:, 2] <= 1e-3):  # box straddles the image plane: test every pixel
        return 0, intrinsics.height, 0, intrinsics.width
    u = intrinsics.fx * cam[:, 0] / cam[:, 2] + intrinsics.cx
    v = intrinsics.fy * cam[:, 1] / cam[:, 2] + intrinsics.cy
    c0, c1 = max(int(np.floor(u.min())), 0), min(int(np.ceil(u.max())) + 1, intrinsics.width)
    r0, r1 = max(int(np.floor(v.min())), 0), min(int(np.ceil(v.max())) + 1, intrinsics.height)
    if c0 >= c1 or r0 >= r1:
        return None
    return r0, r1, c0, c1
