"""Training objective (paper section 3.5): `L = L_flow + L_depth + lambda L_t`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torch import Tensor

from emotive_core.errors import EmotiveError
from emotive_core.model.emotive import EmotiveOutput, flow_at, velocity_at

GAMMA = 0.8  # the paper gives no gamma: RAFT's value (docs/design-choices.md)
LAMBDA_T = 1e-7  # section 3.5
TIME_GRID = 11  # taus 0, 0.1, ..., 1 for L_t (the paper does not give the grid)


class LossInputError(EmotiveError):
    """Ground truth with a shape that does not match the prediction, or an empty prediction list."""


def _valid_mask(valid: Tensor | None, like: Tensor, name: str) -> Tensor:
    """`[B, H, W]` float mask (all ones when None)."""
    b, _, h, w = like.shape
    if valid is None:
        return torch.ones(b, h, w, device=like.device, dtype=like.dtype)
    if valid.dim() == 4 and valid.shape[1] == 1:
        valid = valid[:, 0]
    if tuple(valid.shape) != (b, h, w):
        raise LossInputError(f"{name} must be [B={b}, H={h}, W={w}], got {list(valid.shape)}")
    return valid.to(like.dtype)


def masked_l1(pred: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """Mean over valid pixels of the L1 norm over channels: pred, gt `[B, C, H, W]`, valid `[B, H, W]`."""
    err = (pred - gt).abs().sum(1)
    return (err * valid).sum() / valid.sum().clamp_min(1.0)


def motion_weight(motion: Tensor, min_motion: float) -> Tensor:
    """`min(1, motion / c)` (detached), `c = min_motion` px: caps a motion-in-depth term's per-pixel
    gradient near `1 / c` (our option; section 3.5 is unweighted).

    `M_j = <a_j, b_j> / |b_j|^2` has `|dM_j / dT|` about `1 / |b_j|` (px^-1): pixels that hardly move
    give steep gradients for an M their motion barely determines, and at mid_weight 20 they swamped
    the flow term (grad norm 900 against spatial's 30). motion: `EmotiveOutput.mid_scale` (`|b_j|`,
    views) or `mid_motion` (the fused M's `1 / sum_j (g_j / |b_j|)`), px.
    """
    with torch.no_grad():
        return (motion / min_motion).clamp(max=1.0)


def _check_like(gt: Tensor, pred: Tensor, name: str) -> Tensor:
    if gt.dim() == 3 and pred.shape[1] == 1:
        gt = gt.unsqueeze(1)
    if gt.shape != pred.shape:
        raise LossInputError(f"{name} must be {list(pred.shape)}, got {list(gt.shape)}")
    return gt.to(pred.dtype)


def temporal_gradient_loss(
    output: EmotiveOutput, time_grid: int = TIME_GRID, reduction: str = "sum"
) -> Tensor:
    """`L_t = sum_i |T'(t_{i+1}) - T'(t_i)|_1` on `time_grid` evenly spaced taus in [0, 1].

    Section 3.5 writes an L1 norm over the whole map: summed over pixels, grid steps and (x, y), then
    averaged over the batch (`reduction="sum"`, which gives lambda = 1e-7 a visible effect);
    `reduction="mean"` averages over pixels instead.
    """
    if time_grid < 2:
        raise LossInputError(f"time_grid={time_grid}; L_t needs >= 2 taus")
    taus = torch.linspace(0.0, 1.0, time_grid, device=output.flow.device, dtype=output.flow.dtype)
    vel = velocity_at(output, taus)  # [B, T, 2, H, W] px per unit tau
    diff = (vel[:, 1:] - vel[:, :-1]).abs().sum(dim=(1, 2))  # [B, H, W]
    if reduction == "sum":
        return diff.sum(dim=(1, 2)).mean()
    if reduction == "mean":
        return diff.mean()
    raise LossInputError(f"reduction={reduction!r}; expected 'sum' or 'mean'")


def emotive_loss(
    outputs: Sequence[EmotiveOutput],
    flow_gt: Tensor,
    flow_valid: Tensor | None = None,
    mid_gt: Tensor | None = None,
    mid_valid: Tensor | None = None,
    flow_taus: Mapping[float, tuple[Tensor, Tensor | None]] | None = None,
    gamma: float = GAMMA,
    lambda_t: float = LAMBDA_T,
    time_grid: int = TIME_GRID,
    lt_reduction: str = "sum",
    mid_weight: float = 1.0,
    view_weight: float = 0.0,
    mid_min_motion: float = 0.0,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Sequence losses over the refinements plus the trajectory regulariser.

    outputs: per-iteration predictions (N of them, last = final). flow_gt `[B, 2, H, W]` px over the
    window (tau = 1), flow_valid `[B, H, W]`; mid_gt `[B, 1, H, W]` or `[B, H, W]` (Z1/Z0) with
    mid_valid; flow_taus `{tau: (flow [B, 2, H, W], valid [B, H, W] or None)}` for ground truth at
    intermediate times. Iteration k of N gets weight `gamma^(N-k)`; L1 terms are means over valid
    pixels. `mid_weight` scales `L_depth` (section 3.5 sums the terms unweighted: default 1). `L_t` is
    applied to the final iteration only (the paper gives no per-iteration form).
    `view_weight` (our addition, default 0 = the paper) adds `L_views`, the same sequence loss on each of
    Algorithm 1's views: view j at key time tau_j must give `M_j = 1 + tau_j (M_gt - 1)` (exact when Z is
    linear in tau), i.e. `tau_j |(M_j - 1) / tau_j + 1 - M_gt|`, averaged over the views. Only the fused
    mean is supervised otherwise, and the views can then cancel each other's nonsense (see
    docs/design-choices.md). Outputs without `mid_views` (the spatial variant, whose M is 1, or a model in
    eval mode) add nothing.
    `mid_min_motion` c px (our addition, default 0 = the paper, unweighted): the M terms of each pixel
    are weighted by `motion_weight` (needs `mid_scale` / `mid_motion`, i.e. a temporal model in train
    mode), which caps their per-pixel gradient near `1 / c`; still normalised by the valid-pixel count.
    Returns `(total, parts)` with parts `flow`, `mid`, `flow_taus`, `views`, `temporal` and `epe`
    (final, detached).
    """
    if not outputs:
        raise LossInputError("outputs is empty: the model returned no iteration")
    final = outputs[-1]
    flow_gt = _check_like(flow_gt, final.flow, "flow_gt")
    fvalid = _valid_mask(flow_valid, final.flow, "flow_valid")
    mvalid = None
    if mid_gt is not None:
        mid_gt = _check_like(mid_gt, final.motion_in_depth, "mid_gt")
        mvalid = _valid_mask(mid_valid, final.motion_in_depth, "mid_valid")
    taus = {}
    for tau, (gt, valid) in (flow_taus or {}).items():
        if not 0.0 <= float(tau) <= 1.0:
            raise LossInputError(f"flow_taus key {tau}: tau must lie in [0, 1]")
        taus[float(tau)] = (
            _check_like(gt, final.flow, f"flow_taus[{tau}]"),
            _valid_mask(valid, final.flow, f"flow_taus[{tau}] valid"),
        )
    if not view_weight >= 0:
        raise LossInputError(f"view_weight must be >= 0, got {view_weight}")
    if not mid_min_motion >= 0:
        raise LossInputError(f"mid_min_motion must be >= 0 px, got {mid_min_motion}")
    use_views = view_weight > 0 and mid_gt is not None
    zero = final.flow.new_zeros(())
    l_flow, l_mid, l_taus, l_views = zero, zero, zero, zero
    n = len(outputs)
    for k, out in enumerate(outputs, start=1):
        wk = gamma ** (n - k)
        l_flow = l_flow + wk * masked_l1(out.flow, flow_gt, fvalid)
        if mid_gt is not None and mvalid is not None:
            w_fused, w_views = mvalid, mvalid.unsqueeze(1)
            if mid_min_motion > 0 and out.mid_scale is not None and out.mid_motion is not None:
                w_fused = mvalid * motion_weight(out.mid_motion, mid_min_motion)[:, 0]
                w_views = w_views * motion_weight(out.mid_scale, mid_min_motion)
            # not masked_l1 with a weight: that changes the float summation order, and the shipped default
            # model (MODEL_CARD.md) is reproducible from its config bit for bit with this form
            err = (out.motion_in_depth - mid_gt).abs()[:, 0]  # [B, H, W]
            l_mid = l_mid + wk * (err * w_fused).sum() / mvalid.sum().clamp_min(1.0)
            if use_views and out.mid_views is not None:
                err = (out.key_times * (out.mid_views - mid_gt)).abs() * w_views  # [B, J, H, W]
                l_views = l_views + wk * err.mean(1).sum() / mvalid.sum().clamp_min(1.0)
        for tau, (gt, valid) in taus.items():
            l_taus = l_taus + wk * masked_l1(flow_at(out, tau), gt, valid)
    l_t = temporal_gradient_loss(final, time_grid, lt_reduction) if lambda_t > 0 else zero
    if not mid_weight >= 0:
        raise LossInputError(f"mid_weight must be >= 0, got {mid_weight}")
    total = l_flow + mid_weight * l_mid + view_weight * l_views + l_taus + lambda_t * l_t
    with torch.no_grad():
        epe = ((final.flow - flow_gt).norm(dim=1) * fvalid).sum() / fvalid.sum().clamp_min(1.0)
    return total, {"flow": l_flow, "mid": l_mid, "flow_taus": l_taus, "views": l_views, "temporal": l_t,
                   "epe": epe}
