"""The pinhole camera of both scene families: each pixel's ray, projection, flow to projected points.

Camera frame: x right, y down, z forward (m). Pixel (x, y) looks along the ray (x', y', 1) with
x' = (x - cx) / f and y' = (y - cy) / f, where f, cx, cy come from `SceneConfig.intrinsics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emotive_core.data.synthetic.config import SceneConfig

NEAR_M = 0.05  # m: ray hits and projected points nearer than this (camera z) are ignored


@dataclass(frozen=True, eq=False)  # array fields: compared by identity
class PixelRays:
    """The pixels of an H x W image in row-major order (N = H W): centres `px`, `py` [N] (px),
    camera rays (`ray_x`, `ray_y`, 1) [N] and their squared length `norm2` [N]; f, cx, cy (px)."""

    height: int
    width: int
    f: float
    cx: float
    cy: float
    px: np.ndarray
    py: np.ndarray
    ray_x: np.ndarray
    ray_y: np.ndarray
    norm2: np.ndarray

    @classmethod
    def of(cls, config: SceneConfig) -> PixelRays:
        """The rays of `config`'s image size and intrinsics (float64)."""
        k = config.intrinsics
        f, cx, cy = float(k[0, 0]), float(k[0, 2]), float(k[1, 2])
        xs, ys = np.meshgrid(
            np.arange(config.width, dtype=np.float64), np.arange(config.height, dtype=np.float64)
        )
        px, py = xs.ravel(), ys.ravel()
        ray_x = (px - cx) / f
        ray_y = (py - cy) / f
        return cls(config.height, config.width, f, cx, cy, px, py, ray_x, ray_y, ray_x**2 + ray_y**2 + 1.0)

    def project(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image positions (px) of camera-frame points (x, y, z) (m, any one shape); inf / nan at z = 0."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.f * x / z + self.cx, self.f * y / z + self.cy

    def flow_to(
        self, x: np.ndarray, y: np.ndarray, z: np.ndarray, hit: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(flow float32 [2, H, W] px, defined bool [H, W]): from each pixel to the projection of its
        point (x, y, z) [N] (camera frame, m), defined where `hit` [N] and z > NEAR_M (0 elsewhere)."""
        h, w = self.height, self.width
        ok = hit & (z > NEAR_M)
        u, v = self.project(x, y, z)
        with np.errstate(invalid="ignore"):
            flow = np.stack([np.where(ok, u - self.px, 0.0), np.where(ok, v - self.py, 0.0)])
        return flow.astype(np.float32).reshape(2, h, w), ok.reshape(h, w)
