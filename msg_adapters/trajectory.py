"""The per-pixel trajectory of one window as a multi-channel `32FC<C>` Image, and back.

Layout (docs/interfaces-trajectory.md): `header.stamp` = the window START `t0`; per pixel, row-major,
little- or big-endian float32 channels
    0            degree p (the same at every pixel)
    1            window length dt in seconds (the same at every pixel)
    2 .. 2N+1    control points P_1x, P_1y, ..., P_Nx, P_Ny (px; P_1 = 0)
    2N+2 ..      knots k_0 .. k_{N+p} (N + p + 1 values in [0, 1], clamped)
    .. C-1       weights w_1 .. w_N
so `C = 4 N + p + 3`. The curve `T(tau)` (px, from the pixel's position at `t0`) at time `t` is
`tau = (t - t0) / dt`; evaluate it with `TrajectoryImage.flow_at` (emotive_core.nurbs does the maths).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from emotive_core.nurbs import Trajectory
from msg_adapters.images import Backend, ImageFormatError, image_msg, image_to_numpy

__all__ = ["TrajectoryImage", "image_to_trajectory", "trajectory_msg"]


def trajectory_msg(
    control_points: np.ndarray,
    knots: np.ndarray,
    weights: np.ndarray,
    degree: int,
    window_us: int,
    stamp_ns: int,
    frame_id: str,
    backend: Backend = "rclpy",
) -> Any:
    """Image `32FC<4N+p+3>` from control_points `[N, 2, H, W]` px, knots `[N+p+1, H, W]`, weights
    `[N, H, W]`, `degree` p, the window length (us) and `stamp_ns` = the window start (ROS ns)."""
    ctrl = np.asarray(control_points, np.float32)
    kn = np.asarray(knots, np.float32)
    w = np.asarray(weights, np.float32)
    if ctrl.ndim != 4 or ctrl.shape[1] != 2:
        raise ImageFormatError(f"trajectory: control_points must be [N, 2, H, W], got {ctrl.shape}")
    n, _, height, width = ctrl.shape
    if kn.shape != (n + degree + 1, height, width) or w.shape != (n, height, width):
        raise ImageFormatError(
            f"trajectory: knots {kn.shape} / weights {w.shape} do not fit N={n}, p={degree}, {height}x{width}"
        )
    if int(window_us) <= 0:
        raise ImageFormatError(f"trajectory: window_us={window_us}; expected > 0")
    channels = 4 * n + degree + 3
    out = np.empty((height, width, channels), np.float32)
    out[..., 0] = float(degree)
    out[..., 1] = int(window_us) * 1e-6
    out[..., 2 : 2 + 2 * n] = ctrl.reshape(2 * n, height, width).transpose(1, 2, 0)
    out[..., 2 + 2 * n : 2 + 2 * n + kn.shape[0]] = kn.transpose(1, 2, 0)
    out[..., channels - n :] = w.transpose(1, 2, 0)
    return image_msg(out, f"32FC{channels}", stamp_ns, frame_id, backend)


@dataclass
class TrajectoryImage:
    """A decoded trajectory message: `t0_ns` (window start, ROS ns), `window_s`, and the per-pixel NURBS
    `trajectory` (torch, leading dims `[H, W]`)."""

    t0_ns: int
    window_s: float
    trajectory: Trajectory

    def flow_at(self, tau: float | np.ndarray) -> np.ndarray:
        """Flow `[2, H, W]` (or `[T, 2, H, W]` for an array of taus) px from `t0` to `t0 + tau dt`."""
        taus = np.atleast_1d(np.asarray(tau, np.float64))
        if not ((taus >= 0) & (taus <= 1)).all():
            raise ImageFormatError(f"trajectory: tau {taus.tolist()} outside the window [0, 1]")
        with torch.inference_mode():
            t = torch.as_tensor(taus, dtype=self.trajectory.control_points.dtype)
            pts = self.trajectory.at(t)  # [H, W, T, 2]
        out = pts.permute(2, 3, 0, 1).numpy().astype(np.float32)
        return out if np.ndim(tau) else out[0]

    def flow_at_time(self, t_ns: int) -> np.ndarray:
        """Flow `[2, H, W]` px from the window start to ROS time `t_ns` (inside the window)."""
        return self.flow_at((int(t_ns) - self.t0_ns) * 1e-9 / self.window_s)


def image_to_trajectory(msg: Any) -> TrajectoryImage:
    """Decode a `trajectory_msg` Image (rclpy or rosbags) into a `TrajectoryImage`."""
    enc = str(msg.encoding)
    if not enc.startswith("32FC"):
        raise ImageFormatError(f"trajectory Image: encoding {enc!r} is not 32FC<C>")
    arr = image_to_numpy(msg).astype(np.float32, copy=False)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    height, width, channels = arr.shape
    degree = int(round(float(arr[0, 0, 0])))
    n = (channels - degree - 3) // 4
    if n < degree + 1 or 4 * n + degree + 3 != channels:
        raise ImageFormatError(f"trajectory Image: {channels} channels do not fit degree {degree}")
    t = torch.from_numpy(arr)
    ctrl = t[..., 2 : 2 + 2 * n].reshape(height, width, n, 2)
    knots = t[..., 2 + 2 * n : 2 + 2 * n + n + degree + 1]
    weights = t[..., channels - n :]
    stamp = msg.header.stamp
    return TrajectoryImage(
        int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
        float(arr[0, 0, 1]),
        Trajectory(ctrl, weights, knots, degree),
    )
