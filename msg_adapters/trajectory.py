"""The per-pixel trajectory of one window, on the model's grid, as a multi-channel `32FC<C>` Image, and back.

Layout (docs/interfaces-trajectory.md): `header.stamp` = the window START `t0`; height x width = the
model's grid `h x w` (the sensor's `H x W` scaled by the input_scale s); per pixel, row-major, little- or
big-endian float32 channels
    0            degree p                      \
    1            window length dt in seconds    |
    2            scale s (grid px per sensor px) | the same at every pixel
    3            sensor height H (px)           |
    4            sensor width W (px)           /
    5 .. 2N+4    control points P_1x, P_1y, ..., P_Nx, P_Ny (px of the grid; P_1 = 0)
    2N+5 ..      knots k_0 .. k_{N+p} (N + p + 1 values in [0, 1], clamped)
    .. C-1       weights w_1 .. w_N
so `C = 4 N + p + 6`. The curve at the sensor size is the grid's upsampled by the model's own rule
(`emotive_core.trajectory_grid.upsample_trajectory`); `TrajectoryImage.flow_at` evaluates it at
`tau = (t - t0) / dt` (emotive_core.nurbs does the maths), `native=True` on the grid itself.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from emotive_core.nurbs import Trajectory
from emotive_core.trajectory_grid import TrajectoryGrid, TrajectoryGridError
from msg_adapters.images import Backend, ImageFormatError, image_msg, image_to_numpy

__all__ = ["HEAD_CHANNELS", "TrajectoryImage", "image_to_trajectory", "trajectory_channels", "trajectory_msg"]

#: the per-pixel constant channels before the control points: degree, dt (s), scale, sensor H, sensor W
HEAD_CHANNELS = 5


def trajectory_channels(n_ctrl: int, degree: int) -> int:
    """`C = 4 N + p + 6`: the head, 2 N control point coordinates, N + p + 1 knots, N weights."""
    return HEAD_CHANNELS + 2 * n_ctrl + (n_ctrl + degree + 1) + n_ctrl


def trajectory_msg(
    grid: TrajectoryGrid,
    window_us: int,
    stamp_ns: int,
    frame_id: str,
    backend: Backend = "rclpy",
) -> Any:
    """Image `32FC<4N+p+6>` at the model's grid `h x w` from `grid` (its control points, knots, weights,
    degree, scale and sensor size), the window length (us) and `stamp_ns` = the window start (ROS ns)."""
    if int(window_us) <= 0:
        raise ImageFormatError(f"trajectory: window_us={window_us}; expected > 0")
    n, p = grid.n_ctrl, int(grid.degree)
    height, width = grid.grid_size
    channels = trajectory_channels(n, p)
    out = np.empty((height, width, channels), np.float32)
    out[..., 0] = float(p)
    out[..., 1] = int(window_us) * 1e-6
    out[..., 2] = float(grid.scale)
    out[..., 3], out[..., 4] = grid.sensor_size
    c = HEAD_CHANNELS
    out[..., c : c + 2 * n] = grid.control_points.reshape(2 * n, height, width).transpose(1, 2, 0)
    out[..., c + 2 * n : c + 3 * n + p + 1] = grid.knots.transpose(1, 2, 0)
    out[..., channels - n :] = grid.weights.transpose(1, 2, 0)
    return image_msg(out, f"32FC{channels}", stamp_ns, frame_id, backend)


@dataclass(eq=False)
class TrajectoryImage:
    """A decoded trajectory message: `t0_ns` (window start, ROS ns), `window_s`, and the per-pixel NURBS
    on the model's grid, `native` (`TrajectoryGrid`: its scale and the sensor size included).

    `flow_at` / `flow_at_time` / `trajectory` give the curve at the SENSOR size (upsampled by the model's
    rule, once, cached); with `native=True`, on the model's grid (px of that grid)."""

    t0_ns: int
    window_s: float
    native: TrajectoryGrid

    @property
    def sensor_size(self) -> tuple[int, int]:
        """(H, W)."""
        return self.native.sensor_size

    def trajectory(self, native: bool = False) -> Trajectory:
        """The NURBS (torch, leading dims `[H, W]`; `[h, w]` of the grid with `native`)."""
        return self._native_curve if native else self._sensor_curve

    @functools.cached_property
    def _native_curve(self) -> Trajectory:
        return self.native.trajectory()

    @functools.cached_property
    def _sensor_curve(self) -> Trajectory:
        return self.native.upsampled().trajectory()

    def flow_at(self, tau: float | np.ndarray, native: bool = False) -> np.ndarray:
        """Flow `[2, H, W]` (or `[T, 2, H, W]` for an array of taus) px from `t0` to `t0 + tau dt`
        (`[2, h, w]` px of the model's grid with `native`)."""
        taus = np.atleast_1d(np.asarray(tau, np.float64))
        if not ((taus >= 0) & (taus <= 1)).all():
            raise ImageFormatError(f"trajectory: tau {taus.tolist()} outside the window [0, 1]")
        traj = self.trajectory(native)
        with torch.inference_mode():
            pts = traj.at(torch.as_tensor(taus, dtype=traj.control_points.dtype))  # [H, W, T, 2]
        out = pts.permute(2, 3, 0, 1).numpy().astype(np.float32)
        return out if np.ndim(tau) else out[0]

    def flow_at_time(self, t_ns: int, native: bool = False) -> np.ndarray:
        """Flow `[2, H, W]` px from the window start to ROS time `t_ns` (inside the window)."""
        return self.flow_at((int(t_ns) - self.t0_ns) * 1e-9 / self.window_s, native)


def image_to_trajectory(msg: Any) -> TrajectoryImage:
    """Decode a `trajectory_msg` Image (rclpy or rosbags) into a `TrajectoryImage`; a malformed one
    (encoding, channel count, head channels not constant or out of range) raises ImageFormatError."""
    enc = str(msg.encoding)
    if not enc.startswith("32FC"):
        raise ImageFormatError(f"trajectory Image: encoding {enc!r} is not 32FC<C>")
    arr = image_to_numpy(msg).astype(np.float32, copy=False)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    height, width, channels = arr.shape
    if channels < HEAD_CHANNELS + 1 or height * width == 0:
        raise ImageFormatError(
            f"trajectory Image: {height}x{width}x{channels}; expected > {HEAD_CHANNELS} channels"
        )
    head = arr[0, 0, :HEAD_CHANNELS].astype(np.float64)
    varying = [k for k in range(HEAD_CHANNELS) if not (arr[..., k] == arr[0, 0, k]).all()]
    if varying or not np.isfinite(head).all():
        raise ImageFormatError(
            f"trajectory Image: head channels {varying or head.tolist()} not constant / finite"
        )
    p_f, dt, scale, sensor_h, sensor_w = head.tolist()
    degree = int(p_f)
    n = (channels - degree - HEAD_CHANNELS - 1) // 4
    if degree != p_f or degree < 1 or n < degree + 1 or trajectory_channels(n, degree) != channels:
        raise ImageFormatError(
            f"trajectory Image: {channels} channels do not fit degree {p_f} (C = 4 N + p + 6)"
        )
    if dt <= 0:
        raise ImageFormatError(f"trajectory Image: window length {dt} s; expected > 0")
    if sensor_h != int(sensor_h) or sensor_w != int(sensor_w):
        raise ImageFormatError(f"trajectory Image: sensor size {sensor_h} x {sensor_w} is not whole pixels")
    c = HEAD_CHANNELS
    ctrl = arr[..., c : c + 2 * n].reshape(height, width, n, 2).transpose(2, 3, 0, 1)
    knots = arr[..., c + 2 * n : c + 3 * n + degree + 1].transpose(2, 0, 1)
    weights = arr[..., channels - n :].transpose(2, 0, 1)
    try:
        grid = TrajectoryGrid(
            np.ascontiguousarray(ctrl),
            np.ascontiguousarray(knots),
            np.ascontiguousarray(weights),
            degree,
            float(np.float32(scale)),
            (int(sensor_h), int(sensor_w)),
        )
    except TrajectoryGridError as exc:
        raise ImageFormatError(f"trajectory Image: {exc}") from exc
    stamp = msg.header.stamp
    return TrajectoryImage(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), dt, grid)
