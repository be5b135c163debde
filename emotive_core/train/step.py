"""What one optimisation step is made of: AdamW + OneCycle, a batch split into inputs and targets,
and the loss (`model.losses.emotive_loss` with the `loss` section)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor, nn

from emotive_core.data.loader import TARGET_KEYS
from emotive_core.train.config import LossConfig, OptimConfig


def build_optimizer(model: nn.Module, ocfg: OptimConfig
                    ) -> tuple[torch.optim.AdamW, torch.optim.lr_scheduler.OneCycleLR]:
    """AdamW over the trainable parameters and a OneCycle schedule of `ocfg.steps` steps
    (RAFT: `cycle_momentum=False` with AdamW)."""
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=ocfg.lr, weight_decay=ocfg.weight_decay, eps=ocfg.eps,
                            betas=ocfg.betas)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=ocfg.lr, total_steps=ocfg.steps, pct_start=ocfg.pct_start,
        anneal_strategy=ocfg.anneal_strategy, div_factor=ocfg.div_factor,
        final_div_factor=ocfg.final_div_factor, cycle_momentum=False)
    return opt, sched


def split_batch(batch: Mapping[str, Tensor], device: torch.device
                ) -> tuple[dict[str, Tensor], dict[str, Tensor]]:
    """Collated batch -> (network inputs, targets), both on `device`."""
    inputs = {k: v.to(device, non_blocking=True) for k, v in batch.items()
              if k not in TARGET_KEYS and k != "index"}
    targets = {k: v.to(device, non_blocking=True) for k, v in batch.items() if k in TARGET_KEYS}
    return inputs, targets



def compute_loss(outputs: Sequence[Any], targets: Mapping[str, Tensor], loss_cfg: LossConfig
                 ) -> tuple[Tensor, dict[str, float]]:
    """Total loss (scalar tensor) and its named parts (floats), `model.losses.emotive_loss` on the
    collated targets with `loss_cfg.keywords()`; with `loss_cfg.intermediate`, T(tau) is supervised
    where the targets hold ground truth at tau."""
    from emotive_core.model.losses import emotive_loss

    flow_taus = None
    fa = targets.get("flow_at")
    if loss_cfg.intermediate and fa is not None and fa.shape[1] > 0:
        taus = targets["flow_at_tau"][0].tolist()
        flow_taus = {float(t): (fa[:, j], targets["flow_at_valid"][:, j]) for j, t in enumerate(taus)}
    total, parts = emotive_loss(outputs, targets["flow"], targets["flow_valid"], targets["mid"],
                                targets["mid_valid"], flow_taus, **loss_cfg.keywords())
    return total, {k: float(v.detach()) if isinstance(v, Tensor) else float(v) for k, v in parts.items()}


def grad_norm(params: Sequence[Tensor]) -> float:
    """L2 norm of the `.grad` of `params` (missing gradients count as zero)."""
    sq = [p.grad.detach().float().pow(2).sum() for p in params if p.grad is not None]
    return float(torch.stack(sq).sum().sqrt()) if sq else 0.0


def add_balanced_grads(params: Sequence[Tensor], supervised: Sequence[Tensor | None], share: float
                       ) -> tuple[float, float]:
    """Gradient balancing of a second loss whose gradient is in `p.grad` against the `supervised`
    gradients (one per parameter): `p.grad = g_sup + share * |g_sup| / |g_2| * g_2`, so the second loss
    moves the weights with `share` times the supervised gradient's norm whatever its own scale (the
    CMax focus term's gradient is ~300x smaller than the supervised loss's at the embedded default,
    docs/design-choices.md). Returns `(|g_sup|, |g_2|)`."""
    n_sup = math.sqrt(sum(float(g.detach().float().pow(2).sum()) for g in supervised if g is not None))
    n_2 = grad_norm(params)
    scale = float(share) * n_sup / n_2 if n_2 > 0 else 0.0
    for p, g in zip(params, supervised, strict=True):
        if p.grad is None:
            p.grad = None if g is None else g.clone()
        else:
            p.grad.mul_(scale)
            if g is not None:
                p.grad.add_(g)
    return n_sup, n_2
