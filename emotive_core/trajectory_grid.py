"""The per-pixel trajectory on the model's grid, and the one rule that brings it to the sensor size.

A model run at `input_scale` s < 1 predicts its NURBS on a `ceil(H s) x ceil(W s)` grid; the trajectory
at the sensor's `H x W` is a deterministic function of it (`upsample_trajectory`): control points
bilinear (align_corners False) and divided by s (grid px -> sensor px), knots, weights and key times
nearest. `Motion3D` (emotive_core.model) and the trajectory message (msg_adapters.trajectory) both use
this rule, so a message at the model's grid gives the model's own full-resolution curve.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from emotive_core.errors import EmotiveError
from emotive_core.nurbs import Trajectory

__all__ = ["TrajectoryGrid", "TrajectoryGridError", "upsample_trajectory"]


class TrajectoryGridError(EmotiveError):
    """Trajectory arrays whose shapes, scale or sensor size do not fit together."""


def upsample_trajectory(
    control_points: Tensor,
    knots: Tensor,
    weights: Tensor,
    size: tuple[int, int],
    scale: float,
    key_times: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """The trajectory at the sensor `size` (H, W) of one predicted on a grid at `scale`.

    control_points `[..., N, 2, h, w]` grid px, knots `[..., m, h, w]`, weights and key_times
    `[..., N, h, w]` (any float dtype, the same leading dims) -> the same at `H x W`: control points
    bilinear / `scale` (sensor px), the rest nearest. A grid already at `size` is returned as it is.
    """
    if tuple(control_points.shape[-2:]) == tuple(size):
        return control_points, knots, weights, key_times
    lead = control_points.shape[:-4]
    n, _, h, w = control_points.shape[-4:]
    with torch.inference_mode():
        flat = control_points.reshape(-1, n * 2, h, w)
        ctrl = F.interpolate(flat, size=size, mode="bilinear", align_corners=False)
        ctrl = ctrl.reshape(*lead, n, 2, *size) / scale

        def nearest(x: Tensor) -> Tensor:
            m = x.shape[-3]
            up = F.interpolate(x.reshape(-1, m, h, w), size=size, mode="nearest")
            return up.reshape(*lead, m, *size)

        keys = nearest(key_times) if key_times is not None else None
        return ctrl, nearest(knots), nearest(weights), keys


@dataclass(frozen=True, eq=False)
class TrajectoryGrid:
    """A window's per-pixel NURBS on the model's grid `h x w` (numpy float32).

    control_points `[N, 2, h, w]` px of the grid (P_1 = 0), knots `[N + p + 1, h, w]` (clamped),
    weights `[N, h, w]` (> 0), key_times `[N, h, w]` or None (not needed for the curve), degree p,
    `scale` (grid px per sensor px: the input_scale, in (0, 1]) and `sensor_size` (H, W).
    `upsampled()` is the same trajectory at the sensor size (`upsample_trajectory`).
    """

    control_points: np.ndarray
    knots: np.ndarray
    weights: np.ndarray
    degree: int
    scale: float
    sensor_size: tuple[int, int]
    key_times: np.ndarray | None = None

    def __post_init__(self) -> None:
        ctrl = self.control_points
        if ctrl.ndim != 4 or ctrl.shape[1] != 2:
            raise TrajectoryGridError(f"control_points must be [N, 2, h, w], got {ctrl.shape}")
        n, _, h, w = ctrl.shape
        p = int(self.degree)
        if p < 1 or n < p + 1:
            raise TrajectoryGridError(f"degree {self.degree} with {n} control points; expected 1 <= p < N")
        shapes = {"knots": (n + p + 1, h, w), "weights": (n, h, w)}
        if self.key_times is not None:
            shapes["key_times"] = (n, h, w)
        for name, want in shapes.items():
            got = getattr(self, name).shape
            if got != want:
                raise TrajectoryGridError(
                    f"{name} {got} does not fit N={n}, p={p} on {h}x{w}; expected {want}"
                )
        check_grid(self.grid_size, self.sensor_size, self.scale)

    @property
    def grid_size(self) -> tuple[int, int]:
        """(h, w): the model's grid."""
        return int(self.control_points.shape[2]), int(self.control_points.shape[3])

    @property
    def n_ctrl(self) -> int:
        return int(self.control_points.shape[0])

    def upsampled(self) -> TrajectoryGrid:
        """The trajectory at the sensor size (scale 1; itself when already there), cached."""
        return self._upsampled

    @functools.cached_property
    def _upsampled(self) -> TrajectoryGrid:
        if self.grid_size == self.sensor_size:
            return self
        ctrl, knots, weights, keys = upsample_trajectory(
            torch.from_numpy(self.control_points),
            torch.from_numpy(self.knots),
            torch.from_numpy(self.weights),
            self.sensor_size,
            self.scale,
            None if self.key_times is None else torch.from_numpy(self.key_times),
        )
        return TrajectoryGrid(
            _np32(ctrl),
            _np32(knots),
            _np32(weights),
            self.degree,
            1.0,
            self.sensor_size,
            None if keys is None else _np32(keys),
        )

    def trajectory(self) -> Trajectory:
        """The NURBS of this grid (torch, CPU, views of the arrays) with leading dims `[h, w]`."""
        return Trajectory(
            torch.from_numpy(self.control_points).permute(2, 3, 0, 1),
            torch.from_numpy(self.weights).permute(1, 2, 0),
            torch.from_numpy(self.knots).permute(1, 2, 0),
            int(self.degree),
        )


def check_grid(grid: tuple[int, int], sensor: tuple[int, int], scale: float) -> None:
    """TrajectoryGridError unless `grid` (h, w) is a sensor (H, W) scaled by `scale` in (0, 1]: each
    side within one px of `H * scale` (the grid rounds it up), the sensor's own at scale 1."""
    if not (np.isfinite(scale) and 0.0 < scale <= 1.0):
        raise TrajectoryGridError(f"scale {scale}; expected in (0, 1]")
    if min(sensor) < 1 or min(grid) < 1:
        raise TrajectoryGridError(f"grid {grid} / sensor size {sensor}: sides must be >= 1")
    ok = all(g <= s and abs(g - s * scale) <= 1.0 for g, s in zip(grid, sensor, strict=True))
    if not ok or (scale == 1.0 and tuple(grid) != tuple(sensor)):
        raise TrajectoryGridError(f"grid {grid} is not the sensor size {sensor} at scale {scale}")


def _np32(x: Tensor) -> np.ndarray:
    return x.detach().float().cpu().numpy().astype(np.float32, copy=False)
