"""The sample world: a gravel road through grass with puddles, rocks and trees, under a sky.

World frame ``odom``: x forward along the road, y left, z up; the ground is the plane z = 0.
Everything is drawn from one ``numpy.random.Generator`` seeded by ``seed``, so a seed fixes the
world exactly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "GRASS",
    "ROAD",
    "ROCK",
    "SEMANTIC_CLASSES",
    "SKY",
    "TREE",
    "WATER",
    "Puddle",
    "Road",
    "Rock",
    "Scene",
    "SemanticClass",
    "Tree",
    "build_scene",
]


@dataclass(frozen=True)
class SemanticClass:
    """One ground-truth class of the sample bag's ``/ground_truth/semantic`` topic."""

    class_id: int
    name: str
    color_rgb: tuple[int, int, int]


SEMANTIC_CLASSES: tuple[SemanticClass, ...] = (
    SemanticClass(0, "sky", (135, 190, 235)),
    SemanticClass(1, "road", (140, 125, 110)),
    SemanticClass(2, "grass", (80, 160, 60)),
    SemanticClass(3, "tree", (30, 90, 30)),
    SemanticClass(4, "rock", (120, 120, 120)),
    SemanticClass(5, "water", (40, 80, 170)),
)
SKY, ROAD, GRASS, TREE, ROCK, WATER = (c.class_id for c in SEMANTIC_CLASSES)


@dataclass(frozen=True)
class Road:
    """Road centreline ``y(x) = a1 sin(2 pi x / l1 + p1) + a2 sin(2 pi x / l2 + p2)``."""

    amplitude_m: tuple[float, float]
    wavelength_m: tuple[float, float]
    phase_rad: tuple[float, float]
    half_width_m: float

    def centre_y_m(self, x_m: float | np.ndarray) -> np.ndarray:
        first, second = (
            a * np.sin(2 * np.pi * np.asarray(x_m) / wl + ph)
            for a, wl, ph in zip(self.amplitude_m, self.wavelength_m, self.phase_rad, strict=True)
        )
        return first + second

    def slope(self, x_m: float | np.ndarray) -> np.ndarray:
        """dy/dx of the centreline."""
        first, second = (
            a * 2 * np.pi / wl * np.cos(2 * np.pi * np.asarray(x_m) / wl + ph)
            for a, wl, ph in zip(self.amplitude_m, self.wavelength_m, self.phase_rad, strict=True)
        )
        return first + second

    def lateral_offset_m(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Signed distance from the centreline, measured across the road (gentle-curve approximation)."""
        return (np.asarray(y_m) - self.centre_y_m(x_m)) / np.sqrt(1.0 + self.slope(x_m) ** 2)


@dataclass(frozen=True)
class Tree:
    """A vertical cylindrical trunk from the ground up to the centre of a spherical canopy."""

    x_m: float
    y_m: float
    trunk_radius_m: float
    trunk_height_m: float
    canopy_radius_m: float


@dataclass(frozen=True)
class Rock:
    """An axis-aligned ellipsoid, partly buried in the ground."""

    centre_m: tuple[float, float, float]
    radii_m: tuple[float, float, float]


@dataclass(frozen=True)
class Puddle:
    """Standing water on the road: an axis-aligned ellipse on the ground plane."""

    x_m: float
    y_m: float
    radius_x_m: float
    radius_y_m: float


@dataclass(frozen=True)
class Scene:
    seed: int
    road: Road
    trees: tuple[Tree, ...]
    rocks: tuple[Rock, ...]
    puddles: tuple[Puddle, ...]

    def to_json_dict(self) -> dict[str, object]:
        """Plain data for the bag's ground-truth attachment."""
        out = asdict(self)
        out["classes"] = [asdict(c) for c in SEMANTIC_CLASSES]
        return out


def build_scene(seed: int, x_start_m: float, x_end_m: float) -> Scene:
    """A world covering the road from ``x_start_m`` to ``x_end_m`` plus what can be seen beyond."""
    rng = np.random.default_rng(seed)
    road = Road(
        amplitude_m=(float(rng.uniform(1.5, 2.5)), float(rng.uniform(0.3, 0.6))),
        wavelength_m=(float(rng.uniform(40.0, 55.0)), float(rng.uniform(14.0, 20.0))),
        phase_rad=(float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi))),
        half_width_m=float(rng.uniform(1.6, 2.0)),
    )
    lo, hi = x_start_m - 30.0, x_end_m + 90.0
    return Scene(
        seed=seed,
        road=road,
        trees=_place_trees(rng, road, lo, hi),
        rocks=_place_rocks(rng, road, lo, hi),
        puddles=_place_puddles(rng, road, x_start_m, hi),
    )


def _place_trees(rng: np.random.Generator, road: Road, lo: float, hi: float) -> tuple[Tree, ...]:
    trees = []
    for side in (-1.0, 1.0):
        x = lo + float(rng.uniform(0.0, 4.0))
        while x < hi:
            canopy = float(rng.uniform(1.2, 2.2))
            # canopy never overhangs the road, so the drive never passes through one
            offset = road.half_width_m + canopy + float(rng.uniform(0.8, 9.0))
            y = float(road.centre_y_m(x)) + side * offset
            trees.append(
                Tree(
                    x_m=x,
                    y_m=y,
                    trunk_radius_m=float(rng.uniform(0.12, 0.3)),
                    trunk_height_m=float(rng.uniform(2.2, 3.5)),
                    canopy_radius_m=canopy,
                )
            )
            x += float(rng.uniform(5.0, 11.0))
    return tuple(trees)


def _place_rocks(rng: np.random.Generator, road: Road, lo: float, hi: float) -> tuple[Rock, ...]:
    rocks = []
    x = lo + float(rng.uniform(0.0, 3.0))
    while x < hi:
        side = 1.0 if rng.random() < 0.5 else -1.0
        radii = (float(rng.uniform(0.25, 0.6)), float(rng.uniform(0.2, 0.5)), float(rng.uniform(0.15, 0.4)))
        offset = road.half_width_m + radii[0] + float(rng.uniform(0.2, 2.5))
        y = float(road.centre_y_m(x)) + side * offset
        rocks.append(Rock(centre_m=(x, y, 0.35 * radii[2]), radii_m=radii))
        x += float(rng.uniform(4.0, 9.0))
    return tuple(rocks)


def _place_puddles(rng: np.random.Generator, road: Road, start: float, hi: float) -> tuple[Puddle, ...]:
    puddles = []
    x = start + float(rng.uniform(5.0, 7.0))  # the first one is in view of the first frame
    while x < hi:
        rx, ry = float(rng.uniform(0.6, 1.3)), float(rng.uniform(0.4, 0.8))
        lateral = float(rng.uniform(-1.0, 1.0)) * max(road.half_width_m - ry - 0.2, 0.0)
        puddles.append(Puddle(x_m=x, y_m=float(road.centre_y_m(x)) + lateral, radius_x_m=rx, radius_y_m=ry))
        x += float(rng.uniform(14.0, 26.0))
    return tuple(puddles)
