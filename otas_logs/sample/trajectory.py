"""The robot's drive along the sample road and the camera mounting.

The drive is analytic, but frames are rendered from poses interpolated out of the *published*
50 Hz TF samples, exactly as a reader of the bag will compute them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from otas_logs.geometry.series import TransformSeries
from otas_logs.geometry.transforms import RigidTransform, quat_from_rpy
from otas_logs.sample.scene import Road

__all__ = [
    "BASE_FRAME",
    "CAMERA_LINK_FRAME",
    "OPTICAL_FRAME",
    "WORLD_FRAME",
    "Drive",
    "camera_mount",
]

WORLD_FRAME = "odom"
BASE_FRAME = "base_link"
CAMERA_LINK_FRAME = "camera_link"
OPTICAL_FRAME = "camera_color_optical_frame"

# camera_link (x forward, z up) -> optical (x right, y down, z forward)
_LINK_FROM_OPTICAL = RigidTransform((0.0, 0.015, 0.0), (-0.5, 0.5, -0.5, 0.5))


def camera_mount() -> tuple[RigidTransform, RigidTransform]:
    """Static ``(base_from_camera_link, camera_link_from_optical)``: 1.2 m up, pitched 8 deg down."""
    base_from_link = RigidTransform((0.25, 0.0, 1.2), tuple(quat_from_rpy(0.0, np.deg2rad(8.0), 0.0)))
    return base_from_link, _LINK_FROM_OPTICAL


@dataclass(frozen=True)
class Drive:
    """Driving along the road centreline at ``speed_mps`` with a gently rocking body."""

    road: Road
    x_start_m: float = 0.0
    speed_mps: float = 1.5
    pitch_amplitude_rad: float = 0.025
    roll_amplitude_rad: float = 0.02

    def x_at(self, t_s: float) -> float:
        return self.x_start_m + self.speed_mps * t_s

    def odom_from_base(self, t_s: float) -> RigidTransform:
        """The analytic pose of ``base_link`` in ``odom`` at ``t_s`` seconds after the start."""
        x = self.x_at(t_s)
        y = float(self.road.centre_y_m(x))
        yaw = math.atan(float(self.road.slope(x)))  # libm: numpy's AVX-512 arctan rounds otherwise
        pitch = self.pitch_amplitude_rad * np.sin(2 * np.pi * t_s / 2.7)
        roll = self.roll_amplitude_rad * np.sin(2 * np.pi * t_s / 3.9 + 1.0)
        z = 0.01 * np.sin(2 * np.pi * t_s / 1.3)  # suspension travel
        return RigidTransform((x, y, float(z)), tuple(quat_from_rpy(roll, pitch, yaw)))

    def sample(self, start_ns: int, end_ns: int, rate_hz: float) -> TransformSeries:
        """``odom -> base_link`` sampled at ``rate_hz`` covering ``[start_ns, end_ns]``."""
        period_ns = round(1e9 / rate_hz)
        count = (end_ns - start_ns) // period_ns + 2
        stamps = [start_ns + i * period_ns for i in range(count)]
        samples = [(s, self.odom_from_base((s - start_ns) / 1e9)) for s in stamps]
        return TransformSeries.from_samples(WORLD_FRAME, BASE_FRAME, samples)
