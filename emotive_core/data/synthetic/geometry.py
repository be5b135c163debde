"""Geometry of the driving family: the camera's motion (`EgoMotion`) and textured planes (`Surface`).

World frame = camera frame at t = 0 (metres, seconds; x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

X, Y, Z = 0, 1, 2


@dataclass(frozen=True)
class EgoMotion:
    """Camera motion: constant forward speed (m/s) along the heading, constant yaw rate (rad/s,
    positive turns right, towards +x). Pose at t: centre C(t) [3] and yaw psi(t)."""

    speed_mps: float = 0.0
    yaw_rate_rps: float = 0.0

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(C [T, 3] metres, psi [T] radians) at times t [T] (seconds)."""
        t = np.asarray(t, dtype=np.float64)
        w, v = self.yaw_rate_rps, self.speed_mps
        psi = w * t
        c = np.zeros(t.shape + (3,))
        if abs(w) < 1e-9:
            c[..., Z] = v * t
        else:
            c[..., X] = v / w * (1.0 - np.cos(psi))
            c[..., Z] = v / w * np.sin(psi)
        return c, psi

    def velocity(self, t: float) -> np.ndarray:
        """World velocity [3] of the camera centre at time t (m/s)."""
        psi = self.yaw_rate_rps * t
        return self.speed_mps * np.array([math.sin(psi), 0.0, math.cos(psi)])


@dataclass(frozen=True)
class Surface:
    """A textured plane `P[normal_axis] = origin[normal_axis] + velocity[normal_axis] t` (world, m),
    optionally bounded: local (u, v) = (P - origin(t)) along (u_axis, v_axis) must lie in
    bounds = (u_min, u_max, v_min, v_max) (m; +-inf = unbounded). Its texture moves with it."""

    normal_axis: int
    u_axis: int
    v_axis: int
    origin: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bounds: tuple[float, float, float, float] = (-math.inf, math.inf, -math.inf, math.inf)
    texture: int = 0
    texel_m: float = 0.05
    brightness: float = 1.0
    instance: int = 0
    kind: str = "static"


def yaw_rotation(psi: float) -> np.ndarray:
    """float64 [3, 3] rotation by the yaw `psi` (rad) about the y axis (camera to world)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def corners_in_camera(
    ego: EgoMotion, surface: Surface, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame (x, y, z) [T, 4] (m) of the four corners of the bounded `surface` at times t [T] (s)."""
    c, psi = ego.pose(t)
    u0, u1, v0, v1 = surface.bounds
    origin = np.asarray(surface.origin, np.float64)
    velocity = np.asarray(surface.velocity, np.float64)
    org = origin[None, :] + velocity[None, :] * t[:, None]  # [T, 3]
    pw = np.repeat(org[:, None, :], 4, axis=1)  # [T, 4, 3]
    pw[:, :, surface.u_axis] += np.array([u0, u0, u1, u1])
    pw[:, :, surface.v_axis] += np.array([v0, v1, v0, v1])
    rel = pw - c[:, None, :]
    cs, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
    return cs * rel[..., X] - sn * rel[..., Z], rel[..., Y], sn * rel[..., X] + cs * rel[..., Z]
