"""Event warps: by a flow field at tau = 1 (linear in time) and by each pixel's NURBS trajectory.

An event at pixel `x_e` and window time `tau_e` in [0, 1] is moved to the reference time `tau_ref`
along the motion of the pixel it fired at (Shiba et al. 2022 look the flow up at the event's
pixel, as here): linear `x_e + (tau_ref - tau_e) F(x_e)`, trajectory `x_e + T(tau_ref) - T(tau_e)`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from emotive_core.errors import EmotiveError
from emotive_core.nurbs import Trajectory


class WarpError(EmotiveError):
    """Events and a motion field that do not fit (shapes, window, times)."""


def event_coordinates(
    events: np.ndarray,
    t_start_us: int,
    window_us: int,
    scale: float = 1.0,
    dtype: torch.dtype = torch.float32,
) -> tuple[Tensor, Tensor]:
    """`(xy [N, 2] px times scale, tau [N] in [0, 1])` of `EVENT_DTYPE` events in `[t0, t0 + dt)`."""
    if int(window_us) <= 0:
        raise WarpError(f"window_us={window_us}; expected > 0 us")
    xy = np.stack([events["x"], events["y"]], axis=1).astype(np.float64) * float(scale)
    tau = (events["t"].astype(np.float64) - float(t_start_us)) / float(window_us)
    if tau.size and (tau.min() < 0.0 or tau.max() > 1.0):
        raise WarpError(f"events lie outside the window [{t_start_us}, {t_start_us + window_us}] us")
    return torch.as_tensor(xy, dtype=dtype), torch.as_tensor(tau, dtype=dtype)


def _pixels(xy: Tensor, h: int, w: int) -> tuple[Tensor, Tensor]:
    """Nearest pixel (row, column) of each event, clamped into the image."""
    col = torch.round(xy[:, 0].detach()).long().clamp(0, w - 1)
    row = torch.round(xy[:, 1].detach()).long().clamp(0, h - 1)
    return row, col


def warp_by_flow(xy: Tensor, tau: Tensor, flow: Tensor, tau_ref: float = 0.0) -> Tensor:
    """`xy [N, 2]` moved to `tau_ref` by the flow `[2, H, W]` px per window at the event's pixel."""
    if flow.dim() != 3 or flow.shape[0] != 2:
        raise WarpError(f"flow must be [2, H, W] px, got {tuple(flow.shape)}")
    row, col = _pixels(xy, flow.shape[1], flow.shape[2])
    v = flow[:, row, col].T  # [N, 2]
    return xy + (float(tau_ref) - tau).unsqueeze(-1) * v


def event_trajectories(
    control_points: Tensor, weights: Tensor, knots: Tensor, degree: int, xy: Tensor
) -> Trajectory:
    """The NURBS of each event's pixel, leading dim `[N]`, from per-pixel fields
    control_points `[N_c, 2, H, W]` px, weights `[N_c, H, W]`, knots `[m, H, W]` (gradients kept)."""
    if control_points.dim() != 4 or control_points.shape[1] != 2:
        raise WarpError(f"control_points must be [N_c, 2, H, W], got {tuple(control_points.shape)}")
    h, w = control_points.shape[-2:]
    row, col = _pixels(xy, h, w)
    ctrl = control_points[:, :, row, col].permute(2, 0, 1)  # [N, N_c, 2]
    return Trajectory(ctrl, weights[:, row, col].T.contiguous(), knots[:, row, col].T.contiguous(), degree)


def warp_by_trajectory(
    xy: Tensor,
    tau: Tensor,
    traj: Tensor | Trajectory,
    tau_ref: float = 0.0,
    traj_at_ref: Tensor | None = None,
) -> Tensor:
    """`xy [N, 2]` moved to `tau_ref` along `traj` (leading dim `[N]`, from `event_trajectories`):
    `x_e + T(tau_ref) - T(tau_e)`. `traj_at_ref [N, 2]` reuses a precomputed `T(tau_ref)`."""
    assert isinstance(traj, Trajectory)
    if traj.control_points.shape[0] != xy.shape[0]:
        raise WarpError(f"{traj.control_points.shape[0]} trajectories for {xy.shape[0]} events")
    at_e = traj.at(tau.clamp(0.0, 1.0).unsqueeze(-1))[:, 0]  # [N, 2]
    at_ref = traj.at(float(tau_ref)) if traj_at_ref is None else traj_at_ref
    return xy + at_ref - at_e
