"""Checkpoints in the out dir: `checkpoint_last.pt` (weights + everything to resume exactly) and,
at the end, `model.pt` (weights + model config, for inference); both load with
`Emotive.from_checkpoint`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from emotive_core.errors import EmotiveError
from emotive_core.train.config import TrainConfig, TrainError
from emotive_core.train.distributed import unwrap

if TYPE_CHECKING:
    from emotive_core.train.distributed import TrainModel

CHECKPOINT = "checkpoint_last.pt"
MODEL_FILE = "model.pt"


def save_checkpoints(out: Path, model: TrainModel, cfg: TrainConfig, opt: torch.optim.Optimizer,
                     sched: torch.optim.lr_scheduler.LRScheduler, step: int, elapsed_s: float, final: bool,
                     train_size: tuple[int, int] | None = None, init: dict[str, str] | None = None) -> Path:
    """`checkpoint_last.pt` (weights + resume state) and, when `final`, `model.pt` (weights only),
    atomically, with the model engineer's `save_checkpoint` (both load with `Emotive.from_checkpoint`).
    `init`: the `--init` checkpoint's path and weights' SHA-256, recorded as `extra["init"]`."""
    from emotive_core.model.inference import save_checkpoint

    net = unwrap(model)
    state: dict[str, Any] = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                             "step": int(step),
                             "elapsed_s": float(elapsed_s), "train_config": cfg.to_dict(),
                             "torch_rng": torch.get_rng_state()}
    if next(net.parameters()).is_cuda:
        state["cuda_rng"] = torch.cuda.get_rng_state()
    info = {"step": int(step), "elapsed_s": float(elapsed_s), "train_config": cfg.to_dict()}
    if train_size is not None:  # (H, W) of the training inputs: `input_scale: auto` of the node reads it
        info["train_size"] = [int(train_size[0]), int(train_size[1])]
    if init is not None:  # provenance of a fine-tuning run (a chain of --init stages, e.g. the default)
        info["init"] = dict(init)
    path = out / CHECKPOINT
    save_checkpoint(path, net, extra={**info, "train_state": state})
    if final:
        save_checkpoint(out / MODEL_FILE, net, extra=info)
    return path


def load_train_state(path: Path) -> dict[str, Any]:
    """`{"model": state_dict, optimizer, scheduler, step, elapsed_s, train_config, torch_rng}`
    (`train_config` as stored: load it with `TrainConfig.from_stored`)."""
    from emotive_core.model.inference import read_checkpoint

    try:
        ckpt = read_checkpoint(path)
    except EmotiveError as exc:
        raise TrainError(f"--resume: {exc}") from exc
    state = ckpt.get("extra", {}).get("train_state")
    keys = ("optimizer", "scheduler", "step", "train_config", "torch_rng")
    if not isinstance(state, dict) or any(k not in state for k in keys):
        raise TrainError(f"--resume: checkpoint {path} has no training state ({', '.join(keys)}); "
                         "it is an inference checkpoint")
    return {"model": ckpt["state_dict"], **state}

