"""`train`: the training loop (data, model, optimiser, steps, validation, checkpoints, logs).

Seeded; a checkpoint holds optimiser / scheduler / step / RNG for an exact resume; a wall-clock
budget and Ctrl-C stop cleanly and save. In DDP every rank steps, only rank 0 writes.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
import torch.distributed as dist
import yaml
from torch import nn
from torch.utils.data import DataLoader

from emotive_core.data.loader import (
    AugmentConfig,
    ResumableSampler,
    SampleDataset,
    collate_items,
    seed_everything,
    seed_worker,
)
from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write
from emotive_core.train.checkpoints import CHECKPOINT, load_train_state, save_checkpoints
from emotive_core.train.config import TrainConfig, TrainError
from emotive_core.train.distributed import any_rank, init_distributed, unwrap
from emotive_core.train.interrupt import catch_sigint
from emotive_core.train.logs import read_log, write_logs
from emotive_core.train.step import add_balanced_grads, build_optimizer, compute_loss, split_batch
from emotive_core.train.validation import val_subset, validate

if TYPE_CHECKING:
    from emotive_core.train.distributed import TrainModel


def _open_split(root: str | os.PathLike[str], split: str) -> Any:
    from emotive_core.data.carla import CarlaEvent3D

    return CarlaEvent3D(root, split)


@dataclass
class TrainResult:
    """What one `train` call did: final global step, why it stopped ("steps", "stop_at",
    "time_budget"), the checkpoint written, the last training loss, time spent (s, this call)."""

    step: int
    stop_reason: str
    checkpoint: Path | None
    last_loss: float
    elapsed_s: float
    val: dict[str, float] = field(default_factory=dict)
    net: nn.Module | None = field(default=None, repr=False)  # the trained network (unwrapped), every rank


def train(cfg: TrainConfig, out_dir: str | os.PathLike[str], *, train_set: Any = None, val_set: Any = None,
          data_root: str | os.PathLike[str] | None = None, resume: bool = False,
          max_minutes: float | None = None, steps: int | None = None, stop_at: int | None = None,
          device: str | None = None, progress: bool = True, unlabelled: Sequence[str] | None = None,
          unlabelled_share: float = 1.0, init: str | os.PathLike[str] | None = None,
          unlabelled_warps: Sequence[str] | None = None) -> TrainResult:
    """Train `cfg` into `out_dir`. Data: `train_set` / `val_set` (indexable datasets of `Sample`) or
    `data_root` (CarlaEvent3D layout, splits `cfg.data.train_split` / `val_split`).

    `steps` overrides `cfg.optim.steps` (the OneCycle length); `stop_at` stops at that global step
    (checkpoint saved) so that a `resume=True` call continues exactly; `max_minutes` is a wall-clock
    budget for this call (stop cleanly, save). `unlabelled`: recordings whose self-supervised
    contrast-maximisation loss (one random 100 ms window per step, emotive_core/unsupervised) is mixed in
    by gradient balancing: its gradient, rescaled to `unlabelled_share` times the supervised gradient's
    norm, is added to the supervised one (`step.add_balanced_grads`); `unlabelled_warps`: the warps its
    focus term sharpens (default `loss.WARPS`, both; `("linear",)`: the flow only). `init`: a model
    checkpoint to fine-tune (its model config and weights replace
    `cfg.model` and the random initialisation; the optimiser starts afresh; resume such a run with the
    same `init`). Returns a `TrainResult`.
    """
    t_begin = time.monotonic()
    if not (math.isfinite(unlabelled_share) and unlabelled_share >= 0.0):
        raise TrainError(f"--unlabelled-share {unlabelled_share}: expected a finite number >= 0")
    if steps is not None:
        cfg = dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, steps=int(steps)))
    init_weights: dict[str, torch.Tensor] | None = None
    init_record: dict[str, str] | None = None  # written into the checkpoints: which weights it started from
    if init is not None:
        from emotive_core.model.inference import CheckpointError, load_checkpoint, state_dict_sha256

        try:
            init_net, _ = load_checkpoint(init)
        except CheckpointError as exc:
            raise TrainError(f"--init: {exc}") from exc
        cfg = dataclasses.replace(cfg, model=init_net.cfg)
        init_weights = init_net.state_dict()
        init_record = {"path": str(init), "state_dict_sha256": state_dict_sha256(init_weights)}
    if cfg.run.threads:
        torch.set_num_threads(int(cfg.run.threads))
    env = init_distributed(device)
    out = Path(out_dir)
    ckpt_path = out / CHECKPOINT
    state: dict[str, Any] | None = None
    if resume and ckpt_path.exists():
        state = load_train_state(ckpt_path)
        saved = TrainConfig.from_stored(state["train_config"])
        if saved.model.to_dict() != cfg.model.to_dict():
            raise TrainError(f"--resume: the model config differs from the one in {ckpt_path}")
        if steps is None:
            cfg = dataclasses.replace(cfg, optim=saved.optim)  # keep the schedule that was started
        elif saved.optim.steps != cfg.optim.steps:
            raise TrainError(f"--resume: --steps {cfg.optim.steps} differs from the checkpoint's schedule "
                             f"({saved.optim.steps} steps); OneCycle cannot be stretched")
    elif resume and env.is_main:
        print(f"emotive-train: nothing to resume in {out} (no {CHECKPOINT}); starting at step 0",
              file=sys.stderr)
    elif ckpt_path.exists():
        raise TrainError(f"{ckpt_path} exists; pass --resume to continue it or choose another --out")

    # ---- data
    if train_set is None:
        root = data_root or cfg.data.root
        if root is None:
            raise TrainError("no training data: pass --data ROOT (or set data.root in the config)")
        train_set = _open_split(root, cfg.data.train_split)
        if val_set is None and cfg.data.val_samples > 0:
            try:
                val_set = _open_split(root, cfg.data.val_split)
            except EmotiveError as exc:
                if env.is_main:
                    print(f"emotive-train: no validation split ({exc}); validation off", file=sys.stderr)
    seed = int(cfg.run.seed)
    augment = AugmentConfig.from_dict(cfg.data.augment)
    ds = SampleDataset(train_set, cfg.model, augment, seed=seed)
    sampler = ResumableSampler(ds, num_replicas=env.world_size, rank=env.rank, shuffle=True, seed=seed)
    bs = cfg.data.batch_size
    per_epoch = sampler.num_samples // bs
    if per_epoch < 1:
        raise TrainError(f"training split has {len(ds)} samples: fewer than batch_size {bs} x "
                         f"{env.world_size} processes")
    val_ds = SampleDataset(val_set, cfg.model) if val_set is not None else None
    val_idx = val_subset(val_set, cfg.data.val_samples) if val_set is not None else []
    unl = None
    if unlabelled:
        from emotive_core.recordings.base import split_recording_spec
        from emotive_core.unsupervised.loss import WARPS, check_warps
        from emotive_core.unsupervised.training import WindowSampler, open_recording, self_supervised_loss

        try:
            warps = check_warps(unlabelled_warps or WARPS)
        except ValueError as exc:
            raise TrainError(f"--unlabelled-warp: {exc}") from None
        specs = [split_recording_spec(spec) for spec in unlabelled]
        unl = WindowSampler([open_recording(p, size, hold_back=False) for p, size in specs], seed + env.rank)

    # ---- model, optimiser (same seed on every rank; DDP also broadcasts rank 0's parameters)
    from emotive_core.model.emotive import EmotiveNet

    seed_everything(seed)
    model: TrainModel = EmotiveNet(cfg.model).to(env.device)
    opt, sched = build_optimizer(model, cfg.optim)
    step, elapsed_before = 0, 0.0
    if state is None and init_weights is not None:
        model.load_state_dict(init_weights)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        step = int(state["step"])
        elapsed_before = float(state.get("elapsed_s", 0.0))
        torch.set_rng_state(state["torch_rng"])
        if "cuda_rng" in state and env.device.type == "cuda":
            torch.cuda.set_rng_state(state["cuda_rng"])
    model.train()
    if env.distributed:
        model = nn.parallel.DistributedDataParallel(
            model, device_ids=[env.device.index] if env.device.type == "cuda" else None,
            find_unused_parameters=cfg.run.find_unused_parameters)

    total = cfg.optim.steps
    stop_at = total if stop_at is None else min(int(stop_at), total)
    train_rows = read_log(out / "train_log.csv", step) if state is not None else []
    val_rows = read_log(out / "val_log.csv", step) if state is not None else []
    if env.is_main:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / "config.yaml") as tmp:
            tmp.write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))

    bar = None
    if env.is_main and progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=step, desc="emotive-train", unit="step", dynamic_ncols=True)
    gen = torch.Generator()
    gen.manual_seed(seed)
    loader = DataLoader(ds, batch_size=bs, sampler=sampler, num_workers=cfg.data.num_workers,
                        collate_fn=collate_items, worker_init_fn=seed_worker, generator=gen, drop_last=True,
                        pin_memory=env.device.type == "cuda")
    budget_s = None if max_minutes is None else float(max_minutes) * 60.0
    reason = "steps" if stop_at == total else "stop_at"
    last_loss = math.nan
    last_val: dict[str, float] = {}

    def summary() -> dict[str, Any]:
        return {"step": step, "total_steps": total, "world_size": env.world_size, "device": str(env.device),
                "elapsed_s": elapsed_before + time.monotonic() - t_begin, "stop_reason": reason,
                "config": cfg.to_dict(), "last_val": last_val}

    def run_val() -> None:
        nonlocal last_val
        if env.is_main and val_ds is not None and val_idx:
            last_val = validate(model, val_ds, val_idx, env.device, cfg.run.iters)
            val_rows.append({"step": step, **last_val})
            if bar is not None:
                bar.write(f"step {step}: validation "
                          + ", ".join(f"{k} {v:.4g}" for k, v in last_val.items()))

    def checkpoint(final: bool) -> None:
        if env.is_main:
            save_checkpoints(out, model, cfg, opt, sched, step, elapsed_before + time.monotonic() - t_begin,
                             final, train_size, init_record)
            write_logs(out, train_rows, val_rows, summary(), max(1, cfg.run.log_every), cfg.loss.lambda_t)

    stopped = step >= stop_at
    train_size: tuple[int, int] | None = None
    interrupt, restore_sigint = catch_sigint()
    try:
        while not stopped:
            epoch, within = divmod(step, per_epoch)
            sampler.set_epoch(epoch, start=within * bs)
            ds.set_epoch(epoch)
            for batch in loader:
                inputs, targets = split_batch(batch, env.device)
                if train_size is None:
                    train_size = (int(targets["flow"].shape[-2]), int(targets["flow"].shape[-1]))
                outputs = model(inputs, iters=cfg.run.iters)
                loss, parts = compute_loss(outputs, targets, cfg.loss)
                if not torch.isfinite(loss):
                    raise TrainError(f"step {step + 1}: the loss is {float(loss)}; parts {parts}")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if unl is not None:  # forward + backward after the supervised one's (DDP: one each)
                    params = [p for p in model.parameters() if p.requires_grad]
                    sup_grads = [p.grad for p in params]
                    for p in params:
                        p.grad = None
                    u_batch, u_events = unl.sample(unwrap(model).cfg, env.device)
                    u_loss, u_parts = self_supervised_loss(model, u_batch, u_events, warps)
                    if not torch.isfinite(u_loss):
                        raise TrainError(f"step {step + 1}: the self-supervised loss is {float(u_loss)}")
                    u_loss.backward()
                    n_sup, n_unl = add_balanced_grads(params, sup_grads, unlabelled_share)
                    parts = {**parts, **u_parts, "grad_supervised": n_sup, "grad_cmax": n_unl}
                gnorm = math.nan
                if cfg.optim.clip_grad_norm > 0:
                    gnorm = float(torch.nn.utils.clip_grad_norm_(model.parameters(),
                                                                 cfg.optim.clip_grad_norm))
                lr = float(sched.get_last_lr()[0])
                opt.step()
                sched.step()
                step += 1
                last_loss = float(loss.detach())
                if env.is_main:
                    train_rows.append({"step": step, "epoch": epoch, "lr": lr, "loss": last_loss,
                                       **{f"loss_{k}": v for k, v in parts.items()}, "grad_norm": gnorm,
                                       "elapsed_s": elapsed_before + time.monotonic() - t_begin})
                    if bar is not None:
                        bar.update(1)
                        if step % max(1, cfg.run.log_every) == 0 or step == stop_at:
                            bar.set_postfix(loss=f"{last_loss:.4g}", lr=f"{lr:.2e}")
                over = budget_s is not None and time.monotonic() - t_begin > budget_s
                if budget_s is not None and any_rank(over, env) and step < stop_at:
                    reason = "time_budget"
                    stopped = True
                if any_rank(interrupt.is_set(), env):
                    reason = "interrupted"  # Ctrl-C: the checkpoint below keeps the steps done so far
                    stopped = True
                if step >= stop_at:
                    stopped = True
                if stopped:
                    break
                if cfg.run.val_every > 0 and step % cfg.run.val_every == 0:
                    run_val()
                if cfg.run.checkpoint_every > 0 and step % cfg.run.checkpoint_every == 0:
                    checkpoint(final=False)
    except RuntimeError:  # a Ctrl-C in the terminal also stops the DataLoader workers
        if not interrupt.is_set():
            raise
        reason = "interrupted"
    finally:
        restore_sigint()
    if reason == "steps":
        run_val()
    checkpoint(final=reason == "steps" or reason == "time_budget")
    if bar is not None:
        bar.close()
    if env.distributed:
        dist.barrier()
    if env.initialised_here:
        dist.destroy_process_group()
    return TrainResult(step=step, stop_reason=reason, checkpoint=ckpt_path if env.is_main else None,
                       last_loss=last_loss, elapsed_s=time.monotonic() - t_begin, val=last_val,
                       net=unwrap(model))

