"""Self-supervised contrast-maximisation loss on unlabelled events, along the model's NURBS trajectories.

Each event is warped along its pixel's trajectory `T` to several reference times (Shiba et al., ECCV
2022, "Secrets of Event-Based Optical Flow": multi-reference focus; Hamann et al., ECCV 2024,
MotionPriorCMax: non-linear per-pixel trajectories) and the blurred image of warped events is made
sharp at every reference: `L = mean_ref var(IWE_0) / var(IWE_ref)` (the inverse flow-warp loss:
1 for zero motion, smaller when the warp explains the events), plus a total-variation (Charbonnier)
regulariser on the control points and a motion prior on the trajectory's bend away from the straight
path `tau T(1)`. The same focus term is also taken for the linear warp by the flow
at tau = 1, `T(1)`: with a per-pixel trajectory alone the warp can bend so that every event of a
pixel lands on one point at every reference (event collapse, seen on real recordings); a linear warp
cannot, and it ties `T(1)` to the events. Both warps can still contract the events of a region
into a point (event collapse, Shiba, Aoki and Gallego, Sensors 2022, "Event Collapse in Contrast
Maximization Frameworks"): a deformation term penalises the area change of the warp, `(det(I + dT(tau)/dx)
- 1)^2` at the event pixels, which a rigid motion keeps at 0 and a collapse drives to 1. See
docs/design-choices.md, "Self-supervised loss".
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from emotive_core.model.emotive import EmotiveOutput
from emotive_core.unsupervised.fwl import BLUR_SIGMA_PX
from emotive_core.unsupervised.iwe import gaussian_blur, image_of_warped_events
from emotive_core.unsupervised.warp import event_trajectories, warp_by_flow, warp_by_trajectory

#: reference times (fractions of the window): start, middle and end (Shiba et al. 2022, sec. 3.3)
REFERENCE_TAUS = (0.0, 0.5, 1.0)
#: weight of the total-variation term (design choice: smooth fields, a small fraction of the focus term)
TV_WEIGHT = 0.05
#: Charbonnier epsilon of the total variation and the bend, px
TV_EPS = 1e-3
#: weight of the motion prior on the bend `|T(tau) - tau T(1)|` px at `BEND_TAUS` (design choice, against
#: event collapse along per-pixel trajectories; MotionPriorCMax's low-order motion prior in spirit)
BEND_WEIGHT = 0.05
BEND_TAUS = (0.25, 0.5, 0.75)
#: weight of the deformation term (design choice, against event collapse; Shiba et al. 2022 found an
#: area-deformation regulariser prevents it): a collapse costs about this much, more than the focus
#: term can gain (at most 1); looming at |ln M| = 0.05 costs ~0.01
DEFORM_WEIGHT = 1.0
DEFORM_TAUS = (0.25, 0.5, 0.75, 1.0)
#: the warps the focus term sharpens: each event along its pixel's trajectory to the reference
#: (`trajectory`, the model's own claim) and linearly by the flow `T(1)` (`linear`). `("linear",)`
#: alone leaves the curve's shape to the supervised loss and the bend prior: the trajectory warp can
#: sharpen events by changing a pixel's speed profile, from which Algorithm 1 reads M (design choice,
#: docs/design-choices.md, "Self-supervised loss")
WARPS = ("trajectory", "linear")


def check_warps(warps: Sequence[str]) -> tuple[str, ...]:
    """`warps` in `WARPS` order, or ValueError naming them unless they are a non-empty subset of it."""
    if not warps or set(warps) - set(WARPS):
        raise ValueError(f"warps {' '.join(warps)}: expected one or more of {', '.join(WARPS)}")
    return tuple(w for w in WARPS if w in warps)


def total_variation(control_points: Tensor) -> Tensor:
    """Mean Charbonnier total variation of `[B, N_c, 2, H, W]` control points (px per px)."""
    dx = control_points[..., :, 1:] - control_points[..., :, :-1]
    dy = control_points[..., 1:, :] - control_points[..., :-1, :]
    return torch.sqrt(dx * dx + TV_EPS**2).mean() + torch.sqrt(dy * dy + TV_EPS**2).mean()


def trajectory_bend(output: EmotiveOutput) -> Tensor:
    """Mean Charbonnier distance (px) of `T(tau)` from the straight path `tau T(1)` at `BEND_TAUS`."""
    taus = torch.tensor(BEND_TAUS, dtype=output.flow.dtype, device=output.flow.device)
    at = output.trajectory().at(taus)  # [B, H, W, K, 2]
    straight = taus[:, None] * output.flow.permute(0, 2, 3, 1).unsqueeze(-2)
    return torch.sqrt(((at - straight) ** 2).sum(-1) + TV_EPS**2).mean()


def warp_deformation(output: EmotiveOutput, events: Sequence[tuple[Tensor, Tensor]]) -> Tensor:
    """Mean `(det J - 1)^2` of the warp `x -> x + T(tau)` at `DEFORM_TAUS`, `J = I + dT/dx` by forward
    differences on the output grid, weighted by each pixel's events (`events[b] = (xy [N, 2], tau [N])`
    px of the output grid): 0 for any translation, 1 where a region shrinks to a point."""
    taus = torch.tensor(DEFORM_TAUS, dtype=output.flow.dtype, device=output.flow.device)
    pts = output.trajectory().at(taus)  # [B, H, W, K, 2]
    dx = pts[:, :-1, 1:] - pts[:, :-1, :-1]  # d/dx, [B, H-1, W-1, K, 2]
    dy = pts[:, 1:, :-1] - pts[:, :-1, :-1]  # d/dy
    det = (1 + dx[..., 0]) * (1 + dy[..., 1]) - dy[..., 0] * dx[..., 1]  # [B, H-1, W-1, K]
    penalty = ((det - 1) ** 2).mean(-1)  # [B, H-1, W-1]
    H, W = penalty.shape[-2:]
    terms = []
    for b, (xy, _) in enumerate(events):
        with torch.no_grad():
            ix = xy[:, 0].round().long().clamp(0, W - 1)
            iy = xy[:, 1].round().long().clamp(0, H - 1)
            counts = torch.zeros(H * W, dtype=penalty.dtype, device=penalty.device)
            counts.index_add_(0, iy * W + ix, torch.ones_like(ix, dtype=penalty.dtype))
        total = counts.sum()
        if float(total) > 0:
            terms.append((penalty[b].flatten() * counts).sum() / total)
        else:
            terms.append(penalty[b].mean() * 0.0)
    return torch.stack(terms).mean()


def focus_ratio(
    xy: Tensor,
    tau: Tensor,
    output: EmotiveOutput,
    b: int,
    taus_ref: Sequence[float] = REFERENCE_TAUS,
    warps: Sequence[str] = WARPS,
) -> Tensor:
    """`mean var(blur IWE_0) / var(blur IWE_ref)` over the references and the `warps` (`trajectory`,
    `linear` by `T(1)`) of one batch item's events `xy [N, 2]` (px at the output's resolution) at
    window times `tau [N]`."""
    warps = check_warps(warps)
    size = (int(output.control_points.shape[-2]), int(output.control_points.shape[-1]))
    with torch.no_grad():
        var0 = gaussian_blur(image_of_warped_events(xy, size), BLUR_SIGMA_PX).var(unbiased=False)
    if xy.shape[0] < 2 or float(var0) <= 0.0:
        return output.control_points.sum() * 0.0 + 1.0
    if "trajectory" in warps:
        cp, wt, kn = output.control_points[b], output.weights[b], output.knots[b]
        traj = event_trajectories(cp, wt, kn, output.degree, xy)
    terms = []
    for ref in taus_ref:
        for warp in warps:
            if warp == "trajectory":
                warped = warp_by_trajectory(xy, tau, traj, ref)
            else:
                warped = warp_by_flow(xy, tau, output.flow[b], ref)
            img = gaussian_blur(image_of_warped_events(warped, size), BLUR_SIGMA_PX)
            terms.append(var0 / img.var(unbiased=False).clamp_min(1e-12))
    return torch.stack(terms).mean()


def cmax_loss(
    output: EmotiveOutput,
    events: Sequence[tuple[Tensor, Tensor]],
    taus_ref: Sequence[float] = REFERENCE_TAUS,
    tv_weight: float = TV_WEIGHT,
    bend_weight: float = BEND_WEIGHT,
    deform_weight: float = DEFORM_WEIGHT,
    warps: Sequence[str] = WARPS,
) -> tuple[Tensor, dict[str, float]]:
    """Total self-supervised loss (scalar) and its parts for a batch: `events[b] = (xy [N, 2], tau [N])`
    of batch item `b`, coordinates in px of the output's resolution, tau in [0, 1]; the focus term
    over `warps`."""
    if len(events) != output.control_points.shape[0]:
        raise ValueError(f"{len(events)} event sets for a batch of {output.control_points.shape[0]}")
    focus = torch.stack(
        [focus_ratio(xy, tau, output, b, taus_ref, warps) for b, (xy, tau) in enumerate(events)]
    ).mean()
    tv = total_variation(output.control_points)
    bend = trajectory_bend(output)
    deform = warp_deformation(output, events) if deform_weight > 0 else focus * 0.0
    total = focus + float(tv_weight) * tv + float(bend_weight) * bend + float(deform_weight) * deform
    parts = {
        "cmax_focus": float(focus.detach()),
        "cmax_tv": float(tv.detach()),
        "cmax_bend": float(bend.detach()),
        "cmax_deform": float(deform.detach()),
    }
    return total, parts
