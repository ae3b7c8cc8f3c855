"""The sample rover's spinning LiDAR: a 16-ring scanner ray-cast in the sample scene.

Like a Velodyne VLP-16 it has 16 rings from -15 to +15 degrees and turns at 10 Hz; each revolution
is one ``sensor_msgs/PointCloud2`` in the layout the ROS 2 ``velodyne_pointcloud`` driver writes
(x y z intensity ring time, ``time`` in seconds after the header stamp). The revolution is fired in
1 ms blocks, each from the pose the published TF gives at its time, so a reader that moves each
point with the TF at its own time (deskewing) recovers the exact geometry. Rays without a return
(sky, beyond ``max_range_m``) are left out, as the driver leaves them out. Each point's ground-truth
class is published in the same order on ``TRUTH_TOPIC``.

Ray directions come from libm's sin and cos and every product from ``exact``: the sample's bytes
are test data, the same on every CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from otas_logs.geometry.series import TransformSeries
from otas_logs.geometry.transforms import RigidTransform
from otas_logs.sample.exact import dot, transform
from otas_logs.sample.raycast import MAX_DISTANCE_M, Surface, primitives
from otas_logs.sample.render import classify
from otas_logs.sample.scene import GRASS, ROAD, ROCK, TREE, WATER, Scene

__all__ = ["LIDAR_FRAME", "LIDAR_TOPIC", "TRUTH_TOPIC", "LidarScan", "SampleLidar"]

LIDAR_TOPIC = "/velodyne_points"
TRUTH_TOPIC = "/ground_truth/velodyne_points"
LIDAR_FRAME = "velodyne"
_EPS = 1e-9
_ROOF = RigidTransform((0.1, 0.0, 1.55), (0.0, 0.0, 0.0, 1.0))  # behind and above the front camera
# an intensity per class, as a scanner's reflectivity would tell them apart
_INTENSITY = {ROAD: 38.0, GRASS: 21.0, TREE: 14.0, ROCK: 55.0, WATER: 3.0}


@dataclass(frozen=True)
class LidarScan:
    """One revolution: points in the LiDAR frame, per point ring, time after the stamp, class."""

    stamp_ns: int
    xyz_m: np.ndarray  # (N, 3) float32
    intensity: np.ndarray  # (N,) float32
    ring: np.ndarray  # (N,) uint16
    time_s: np.ndarray  # (N,) float32, seconds after stamp_ns
    class_id: np.ndarray  # (N,) uint8, the sample's semantic classes


@dataclass(frozen=True)
class SampleLidar:
    """A 16-ring scanner on the rover's roof, behind and above the front camera."""

    base_from_lidar: RigidTransform = _ROOF
    rings: int = 16
    lowest_deg: float = -15.0
    highest_deg: float = 15.0
    columns: int = 900  # 0.4 degrees apart at 10 Hz
    blocks: int = 100  # the columns fired in each 1 ms of a 100 ms revolution share a pose
    period_ns: int = 100_000_000
    max_range_m: float = 100.0
    range_noise_m: float = 0.01

    def __post_init__(self) -> None:
        if self.columns % self.blocks or self.period_ns % self.blocks:
            raise ValueError("a LiDAR's columns and period must divide into its blocks")

    def directions(self) -> np.ndarray:
        """(columns, rings, 3) unit rays in the LiDAR frame (x forward, y left, z up), clockwise
        from straight behind, as the scanner turns."""
        out = np.empty((self.columns, self.rings, 3))
        step = (self.highest_deg - self.lowest_deg) / (self.rings - 1)
        for j in range(self.columns):
            az = math.pi - 2.0 * math.pi * j / self.columns
            for r in range(self.rings):
                el = math.radians(self.lowest_deg + r * step)
                out[j, r] = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
        return out

    def scan(self, scene: Scene, odom_from_base: TransformSeries, stamp_ns: int, seed: int) -> LidarScan:
        """The revolution that starts at ``stamp_ns``."""
        dirs = self.directions()
        per_block = self.columns // self.blocks
        block_ns = self.period_ns // self.blocks
        origins, world_dirs, times = [], [], []
        for b in range(self.blocks):
            t_ns = b * block_ns
            pose = odom_from_base.at(stamp_ns + t_ns).compose(self.base_from_lidar).matrix()
            d = dirs[b * per_block : (b + 1) * per_block].reshape(-1, 3)
            world_dirs.append(transform(d, pose[:3, :3]))
            origins.append(np.broadcast_to(pose[:3, 3], d.shape))
            times.append(np.full(len(d), t_ns / 1e9))
        origin, direction = np.concatenate(origins), np.concatenate(world_dirs)
        t, surface = _cast(scene, origin, direction, self.max_range_m)
        hit = np.isfinite(t)
        noise = np.random.default_rng([seed, stamp_ns % 1_000_000_007, 11]).normal(
            0.0, self.range_noise_m, hit.sum()
        )
        points_world = origin[hit] + direction[hit] * t[hit][:, None]
        class_id = classify(scene, surface[hit], points_world)
        local = dirs[: per_block * self.blocks].reshape(-1, 3)[hit]
        xyz = local * (t[hit] + noise)[:, None]
        rings = np.tile(np.arange(self.rings, dtype=np.uint16), per_block * self.blocks)[hit]
        intensity = np.array([_INTENSITY.get(int(c), 0.0) for c in range(256)], dtype=np.float32)[class_id]
        return LidarScan(
            stamp_ns,
            xyz.astype(np.float32),
            intensity,
            rings,
            np.concatenate(times)[hit].astype(np.float32),
            class_id,
        )


def _cast(
    scene: Scene, origin: np.ndarray, direction: np.ndarray, max_range_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter (metres: the rays are unit) and surface of each ray's first hit (inf: none)."""
    n = len(direction)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(direction[:, 2] < -_EPS, -origin[:, 2] / direction[:, 2], np.inf)
    t = np.where((t > 0) & (t < min(max_range_m, MAX_DISTANCE_M)), t, np.inf)
    surface = np.where(np.isfinite(t), Surface.GROUND, Surface.NONE).astype(np.uint8)
    centre = origin.mean(axis=0)
    for lo, hi, code, test in primitives(scene, centre):
        mid, radius = (lo + hi) / 2.0, float(np.sqrt(dot(hi - lo, hi - lo))) / 2.0 + 0.5
        v = mid - centre
        distance = float(np.sqrt(dot(v, v)))
        if distance - radius > max_range_m:
            continue
        if distance > radius:  # only the rays in the cone of the primitive's bounding sphere
            cone = math.sqrt(1.0 - (radius / distance) ** 2)
            rays = np.flatnonzero(dot(direction, v / distance) >= cone)
        else:
            rays = np.arange(n)
        if rays.size == 0:
            continue
        hit_t, _ = test(origin[rays], direction[rays])
        closer = hit_t < t[rays]
        t[rays[closer]] = hit_t[closer]
        surface[rays[closer]] = code
    t = np.where(t <= max_range_m, t, np.inf)
    return t, surface
