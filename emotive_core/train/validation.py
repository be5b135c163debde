"""Periodic validation: EPE, Fl and log-mid over an evenly spread subset of the val split."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from emotive_core.data.loader import SampleDataset, collate_items
from emotive_core.train.distributed import unwrap as _unwrap

if TYPE_CHECKING:
    from emotive_core.train.distributed import TrainModel
from emotive_core.train.step import split_batch


def val_subset(dataset: Any, n: int) -> list[int]:
    """`n` indices of `dataset` spread evenly over it (all of them when it has at most `n`)."""
    total = len(dataset)
    if n <= 0 or total == 0:
        return []
    if n >= total:
        return list(range(total))
    return sorted({int(i) for i in np.linspace(0, total - 1, n).round()})


@torch.no_grad()
def validate(model: TrainModel, dataset: SampleDataset, indices: Sequence[int], device: torch.device,
             iters: int | None = None) -> dict[str, float]:
    """EPE / Fl (flow_valid) and log-mid (Expansion's |ln M_gt| < ln 2 rule) over `indices`, one
    sample at a time (full sensor size)."""
    from emotive_core.metrics import MetricAccumulator
    from emotive_core.scoring import WindowTruth, score_window

    net = _unwrap(model)
    was_training = net.training
    net.eval()
    acc = MetricAccumulator()
    for i in indices:
        item = collate_items([dataset[i]])
        inputs, targets = split_batch(item, device)
        out = net(inputs, iters=iters, all_outputs=False)[-1]
        tg = {k: targets[k][0].cpu() for k in ("flow", "flow_valid", "mid", "mid_valid")}
        truth = WindowTruth(tg["flow"], tg["flow_valid"], tg["mid"], tg["mid_valid"])
        acc.add_score(score_window(out.flow[0].float().cpu(), out.motion_in_depth[0, 0].float().cpu(), truth))
    net.train(was_training)
    means = acc.means("image")
    return {k: means[k] for k in ("epe", "fl", "log_mid") if k in means}

