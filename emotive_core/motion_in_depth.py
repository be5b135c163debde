"""Motion in depth `M = Z(tau_1) / Z(0)` from a trajectory (section 3.4, supplementary, Algorithm 1).

Per image axis, with `tau_0 = 0`: `M = (T'(0) tau_1 + T(tau_1)) / (T'(tau_1) tau_1 + T(tau_1))`,
exact for a point with constant 3D velocity under a pinhole camera. The two axes give two
estimates of one scalar; they are combined by least squares `M = (<a, b> + eps) / (<b, b> + eps)`
with `a = T'(0) tau_1 + T(tau_1)`, `b = T'(tau_1) tau_1 + T(tau_1)`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from emotive_core.errors import EmotiveError
from emotive_core.nurbs import Trajectory

#: Regulariser of the least squares in px^2 (units of the trajectory): pulls M -> 1 where
#: |b| is below ~0.01 px, i.e. where the motion is too small to carry depth information.
#: Method-notes choice; the paper has no regulariser (0/0 for a static pixel).
MID_EPS = 1e-4


class MotionInDepthError(EmotiveError):
    """Bad input to motion in depth: shapes, axis length, times outside (0, 1]."""


def _check_taus(taus: Sequence[float] | Tensor, name: str = "taus") -> list[float]:
    """Validate times in (0, 1]; returns them as floats (an empty list for a tensor, checked in place)."""
    if isinstance(taus, Tensor):  # per-pixel times: check without a Python round trip
        if taus.numel() == 0:
            raise MotionInDepthError(f"{name} must hold at least one time in (0, 1], got none")
        if bool(((taus <= 0) | (taus > 1) | ~torch.isfinite(taus)).any()):
            raise MotionInDepthError(
                f"{name} must lie in (0, 1]; got values in [{float(taus.min())}, {float(taus.max())}]"
            )
        return []
    vals = [float(t) for t in taus]
    if not vals:
        raise MotionInDepthError(f"{name} must hold at least one time in (0, 1], got none")
    bad = [t for t in vals if not 0.0 < t <= 1.0]
    if bad:
        raise MotionInDepthError(f"{name} must lie in (0, 1]; got {bad}")
    return vals


def motion_in_depth_from_values(
    disp: Tensor,
    vel0: Tensor,
    vel1: Tensor,
    tau1: float | Tensor = 1.0,
    eps: float = MID_EPS,
    dim: int = -1,
) -> Tensor:
    """`M` from trajectory values: disp `T(tau1)` px, vel0 `T'(0)`, vel1 `T'(tau1)` px per unit tau.

    All three share one shape with a length-2 axis (x, y) at `dim` (e.g. `[..., 2]` or
    `[B, 2, H, W]` with `dim=1`); they must broadcast. `tau1` is a float in (0, 1] or a tensor
    broadcastable to the output (the shape with `dim` removed). Returns `M` (dimensionless).
    """
    for name, x in (("disp", disp), ("vel0", vel0), ("vel1", vel1)):
        if not isinstance(x, Tensor) or x.dim() == 0 or x.shape[dim] != 2:
            shape = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
            raise MotionInDepthError(
                f"{name} must be a tensor with 2 (x, y) entries along dim {dim}, got {shape}"
            )
    if isinstance(tau1, Tensor) and tau1.dim() > 0:
        _check_taus(tau1, "tau1")
        nd = max(disp.dim(), vel0.dim(), vel1.dim())
        neg = dim - nd if dim >= 0 else dim  # the axis position counted from the end
        tau: float | Tensor = tau1.to(disp.dtype).unsqueeze(neg)
    else:
        tau = _check_taus([float(tau1)], "tau1")[0]
    a = vel0 * tau + disp
    b = vel1 * tau + disp
    return ((a * b).sum(dim) + eps) / ((b * b).sum(dim) + eps)


def motion_in_depth(traj: Trajectory, tau1: float = 1.0, eps: float = MID_EPS) -> Tensor:
    """`M = Z(tau1) / Z(0)` per pixel from a trajectory with leading dims `...` -> `[...]`."""
    tau1 = _check_taus([tau1], "tau1")[0]
    curve, vel = traj.at_and_velocity([0.0, tau1])
    return motion_in_depth_from_values(curve[..., 1, :], vel[..., 0, :], vel[..., 1, :], tau1, eps)


def convert_motion_in_depth(mid: Tensor, tau_from: float | Tensor, tau_to: float | Tensor) -> Tensor:
    """Multi-view relation (section 3.4): `M_to = (tau_to / tau_from)(M_from - 1) + 1`."""
    return (tau_to / tau_from) * (mid - 1.0) + 1.0


#: how the per-view estimates are combined at tau = 1: "mean" (Algorithm 1) or "lsq" (our option)
FUSIONS = ("mean", "lsq")


def fuse_views_to_one(mids: Tensor, taus: Tensor, mode: str = "mean") -> Tensor:
    """Combine views `M_i` at times `taus` (both `[..., J]`, taus in (0, 1]) into `M` at tau = 1: `[...]`.

    `mean`: Algorithm 1, the mean of `(1 / tau_i)(M_i - 1) + 1`. `lsq`: the least-squares line through
    the origin of `M_i - 1 = s tau_i`, i.e. `1 + sum tau_i (M_i - 1) / sum tau_i^2`. Both are exact when
    Z is linear in tau. lsq weights view i by tau_i^2, so a short view (whose error the mean
    multiplies by 1 / tau_i) counts less.
    """
    if mode == "mean":
        return convert_motion_in_depth(mids, taus, 1.0).mean(-1)
    if mode == "lsq":
        return 1.0 + ((mids - 1.0) * taus).sum(-1) / (taus * taus).sum(-1)
    raise MotionInDepthError(f"fusion mode {mode!r}; expected one of {FUSIONS}")


def fusion_gains(taus: Tensor, mode: str = "mean") -> Tensor:
    """`dM / dM_i` of `fuse_views_to_one` (it is linear in the views): taus `[..., J]` -> `[..., J]`.

    mean: `1 / (J tau_i)`; lsq: `tau_i / sum_k tau_k^2`.
    """
    if mode == "mean":
        return 1.0 / (taus * taus.shape[-1])
    if mode == "lsq":
        return taus / (taus * taus).sum(-1, keepdim=True)
    raise MotionInDepthError(f"fusion mode {mode!r}; expected one of {FUSIONS}")


def fuse_motion_in_depth(mids: Tensor, taus: Sequence[float], tau_k: float = 1.0, dim: int = -1) -> Tensor:
    """Algorithm 1 fusion: mids `M_i` at `taus[i]` stacked along `dim` -> mean of `M_{i,k}` at `tau_k`."""
    vals = _check_taus(taus.flatten().tolist() if isinstance(taus, Tensor) else taus)
    tau_k = _check_taus([tau_k], "tau_k")[0]
    if mids.dim() == 0 or mids.shape[dim] != len(vals):
        raise MotionInDepthError(
            f"mids must have len(taus) = {len(vals)} entries along dim {dim}, got {tuple(mids.shape)}"
        )
    shape = [1] * mids.dim()
    shape[dim] = len(vals)
    t = torch.tensor(vals, dtype=mids.dtype, device=mids.device).reshape(shape)
    return convert_motion_in_depth(mids, t, tau_k).mean(dim)


def fused_motion_in_depth(
    traj: Trajectory, taus: Sequence[float], tau_k: float = 1.0, eps: float = MID_EPS
) -> Tensor:
    """Algorithm 1: `M_i` at each `tau_i` in (0, 1], converted to `tau_k`, averaged -> `[...]`."""
    vals = _check_taus(taus)
    curve, vel = traj.at_and_velocity([0.0, *vals])  # [..., K+1, 2]
    t = torch.tensor(vals, dtype=curve.dtype, device=curve.device)
    mids = motion_in_depth_from_values(curve[..., 1:, :], vel[..., :1, :], vel[..., 1:, :], t, eps)
    return fuse_motion_in_depth(mids, vals, tau_k)
