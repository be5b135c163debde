"""`emotive-train`: config-driven training of `EmotiveNet` (paper section 4.1, "Implementation").

AdamW + OneCycle + gradient clipping, seeded, checkpoints with optimiser / scheduler / step for an
exact resume, a wall-clock budget, tqdm progress, CSV / JSON logs and a loss-curve PNG, periodic
validation (EPE, Fl, log-mid). Multi-process with `torchrun` (PyTorch DDP: gloo on CPU, nccl on
CUDA; a `DistributedSampler` per rank; only rank 0 writes). `data.batch_size` is per process.

    emotive-train --config emotive_core/configs/train_cpu_small.yaml --data DATA --out OUT
    torchrun --nproc_per_node 4 -m emotive_core.train --config CFG --data DATA --out OUT

Files in the out dir: `checkpoint_last.pt` (everything to resume), `model.pt` (weights + model
config, for inference), `train_log.csv`, `val_log.csv`, `log.json`, `loss_curve.png`,
`config.yaml` (the resolved configuration).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import io
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import yaml
from torch import Tensor, nn
from torch.utils.data import DataLoader

from emotive_core.data.loader import (
    TARGET_KEYS,
    AugmentConfig,
    ResumableSampler,
    SampleDataset,
    collate_items,
    seed_everything,
    seed_worker,
)
from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write
from emotive_core.model.config import ModelConfig
from emotive_core.model.losses import LAMBDA_T

__all__ = [
    "TrainError",
    "OptimConfig",
    "DataConfig",
    "RunConfig",
    "TrainConfig",
    "DistEnv",
    "TrainResult",
    "apply_overrides",
    "init_distributed",
    "build_optimizer",
    "split_batch",
    "compute_loss",
    "train",
    "main",
]

CHECKPOINT = "checkpoint_last.pt"
MODEL_FILE = "model.pt"


class TrainError(EmotiveError):
    """Bad training configuration, data or out-dir state; the message names what is wrong."""


# ------------------------------------------------------------------------------------------- config
def _from_mapping(cls: type, data: Mapping[str, Any] | None, section: str) -> Any:
    data = dict(data or {})
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise TrainError(f"unknown keys {unknown} in config section '{section}'; known: {sorted(known)}")
    try:
        return cls(**data)
    except (TypeError, ValueError) as exc:
        raise TrainError(f"config section '{section}': {exc}") from exc


@dataclass
class OptimConfig:
    """AdamW + OneCycle (paper: "AdamW ... gradient clipping and the OneCycle learning rate policy
    over 60,000 iterations"). The paper gives no lr / weight decay: RAFT / E-RAFT values (choice)."""

    steps: int = 60_000  # paper: 60k iterations; the OneCycle length
    lr: float = 2e-4  # peak lr; paper silent -> E-RAFT / RAFT (2e-4 .. 4e-4)
    weight_decay: float = 1e-4  # paper silent -> RAFT
    eps: float = 1e-8  # RAFT
    betas: tuple[float, float] = (0.9, 0.999)
    pct_start: float = 0.05  # RAFT
    anneal_strategy: str = "linear"  # RAFT
    div_factor: float = 25.0  # torch default: initial lr = lr / 25
    final_div_factor: float = 1e4  # torch default
    clip_grad_norm: float = 1.0  # RAFT; <= 0 disables clipping

    def __post_init__(self) -> None:
        # PyYAML reads "1e-3" (no dot) as a string: accept any number spelling here
        for name in ("lr", "weight_decay", "eps", "pct_start", "div_factor", "final_div_factor",
                     "clip_grad_norm"):
            try:
                setattr(self, name, float(getattr(self, name)))
            except (TypeError, ValueError):
                raise TrainError(f"optim.{name}={getattr(self, name)!r}; expected a number") from None
        self.betas = (float(self.betas[0]), float(self.betas[1]))
        if not isinstance(self.steps, int) or self.steps < 1:
            raise TrainError(f"optim.steps={self.steps!r}; expected a positive integer")
        if not self.lr > 0:
            raise TrainError(f"optim.lr={self.lr}; expected > 0")
        if not 0.0 < self.pct_start < 1.0:
            raise TrainError(f"optim.pct_start={self.pct_start}; expected in (0, 1)")
        if self.anneal_strategy not in ("linear", "cos"):
            raise TrainError(f"optim.anneal_strategy={self.anneal_strategy!r}; expected 'linear' or 'cos'")


@dataclass
class DataConfig:
    """Where the data is and how it is batched. `generate` records the `emotive-generate` call that
    makes the data (sequences, samples_per_seq, height, width, seed); it is not run by training."""

    root: str | None = None
    train_split: str = "train"
    val_split: str = "val"
    batch_size: int = 2  # per process
    num_workers: int = 0
    val_samples: int = 16  # validation uses this many samples, evenly spread over the val split
    augment: dict[str, Any] = field(default_factory=dict)
    generate: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise TrainError(f"data.batch_size={self.batch_size!r}; expected a positive integer")
        if self.num_workers < 0 or self.val_samples < 0:
            raise TrainError("data.num_workers and data.val_samples must be >= 0")
        AugmentConfig.from_dict(self.augment)  # validate early


@dataclass
class RunConfig:
    """Seeding, cadence (in optimiser steps) and the GRU iterations used in training."""

    seed: int = 0
    checkpoint_every: int = 1000
    val_every: int = 1000  # 0 disables periodic validation (it still runs at the end if a val set exists)
    log_every: int = 10  # progress-bar refresh and curve smoothing window
    iters: int | None = None  # GRU refinements in training (None: model.iters)
    threads: int | None = None  # torch.set_num_threads (None: leave torch's default)
    find_unused_parameters: bool = False  # DDP


@dataclass
class TrainConfig:
    """The whole YAML: sections `model` (ModelConfig), `optim`, `loss` (losses keywords), `data`, `run`."""

    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: dict[str, Any] = field(default_factory=dict)
    data: DataConfig = field(default_factory=DataConfig)
    run: RunConfig = field(default_factory=RunConfig)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """From a mapping; unknown sections or keys raise TrainError naming them."""
        if not isinstance(data, Mapping):
            raise TrainError(f"training config must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - {"model", "optim", "loss", "data", "run"})
        if unknown:
            raise TrainError(f"unknown config sections {unknown}; known: data, loss, model, optim, run")
        try:
            model = ModelConfig.from_dict(dict(data.get("model") or {}))
        except EmotiveError as exc:
            raise TrainError(f"config section 'model': {exc}") from exc
        loss = dict(data.get("loss") or {})
        return cls(model=model, optim=_from_mapping(OptimConfig, data.get("optim"), "optim"), loss=loss,
                   data=_from_mapping(DataConfig, data.get("data"), "data"),
                   run=_from_mapping(RunConfig, data.get("run"), "run"))

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> TrainConfig:
        """Load a YAML file; a bundled name (`train_cpu_small`) is looked up in emotive_core/configs."""
        p = Path(path)
        if not p.exists():
            bundled = Path(__file__).resolve().parent / "configs" / f"{path}.yaml"
            if bundled.exists():
                p = bundled
            else:
                raise TrainError(f"training config {path} does not exist (nor as a bundled config)")
        try:
            data = yaml.safe_load(p.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise TrainError(f"cannot read training config {p}: {exc}") from exc
        try:
            return cls.from_dict(data or {})
        except TrainError as exc:
            raise TrainError(f"{p}: {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        """Plain builtins (YAML / JSON / `torch.save(weights_only)` safe)."""
        optim = dataclasses.asdict(self.optim)
        optim["betas"] = list(optim["betas"])
        return {"model": self.model.to_dict(), "optim": optim, "loss": dict(self.loss),
                "data": dataclasses.asdict(self.data), "run": dataclasses.asdict(self.run)}


def apply_overrides(cfg: TrainConfig, items: Sequence[str]) -> TrainConfig:
    """`SECTION.KEY=VALUE` overrides (VALUE parsed as YAML), e.g. `model.variant=uniform`,
    `optim.lr=1e-3`, `data.augment.crop=[64,96]`. Unknown keys raise TrainError."""
    data = cfg.to_dict()
    for item in items:
        key, sep, raw = item.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) < 2 or not all(parts):
            raise TrainError(f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. model.variant=uniform")
        node = data
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                node[p] = {} if p not in node else node[p]
                if not isinstance(node[p], dict):
                    raise TrainError(f"--set {item!r}: {p!r} is not a section")
            node = node[p]
        try:
            node[parts[-1]] = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise TrainError(f"--set {item!r}: the value is not valid YAML ({exc})") from exc
    return TrainConfig.from_dict(data)


# ---------------------------------------------------------------------------------------- distributed
@dataclass
class DistEnv:
    """This process's place in a (possibly single-process) run."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    initialised_here: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def init_distributed(device: str | None = None, timeout_s: float = 1800.0) -> DistEnv:
    """Read torchrun's `RANK` / `WORLD_SIZE` / `LOCAL_RANK`; start the process group (nccl on CUDA,
    gloo on CPU) when `WORLD_SIZE > 1`. `device`: "cpu", "cuda", "cuda:N" or None (CUDA if present,
    one GPU per local rank)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device is None:
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise TrainError(f"--device {device}: CUDA is not available on this machine")
        if dev.index is None:
            dev = torch.device("cuda", local % torch.cuda.device_count())
        torch.cuda.set_device(dev)
    here = False
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if dev.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, rank=rank, world_size=world,
                                timeout=datetime.timedelta(seconds=timeout_s))
        here = True
    return DistEnv(rank=rank, world_size=world, local_rank=local, device=dev, initialised_here=here)


def _any_rank(flag: bool, env: DistEnv) -> bool:
    """True on every rank if `flag` is true on any rank (a collective in DDP)."""
    if not env.distributed:
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=env.device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


# ------------------------------------------------------------------------------------------ pieces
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


def compute_loss(outputs: Sequence[Any], targets: Mapping[str, Tensor], loss_cfg: Mapping[str, Any]
                 ) -> tuple[Tensor, dict[str, float]]:
    """Total loss (scalar tensor) and its named parts (floats), `model.losses.emotive_loss` on the
    collated targets. `loss_cfg`: emotive_loss keywords (gamma, lambda_t, time_grid, lt_reduction)
    plus `intermediate` (default True: supervise T(tau) where ground truth at tau exists)."""
    from emotive_core.model.losses import emotive_loss

    kw = dict(loss_cfg)
    use_taus = bool(kw.pop("intermediate", True))
    flow_taus = None
    fa = targets.get("flow_at")
    if use_taus and fa is not None and fa.shape[1] > 0:
        taus = targets["flow_at_tau"][0].tolist()
        flow_taus = {float(t): (fa[:, j], targets["flow_at_valid"][:, j]) for j, t in enumerate(taus)}
    try:
        total, parts = emotive_loss(outputs, targets["flow"], targets["flow_valid"], targets["mid"],
                                    targets["mid_valid"], flow_taus, **kw)
    except TypeError as exc:
        raise TrainError(f"config section 'loss': {exc}") from exc
    return total, {k: float(v.detach()) if isinstance(v, Tensor) else float(v) for k, v in parts.items()}


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


# ------------------------------------------------------------------------------------------ data
def _open_split(root: str | os.PathLike[str], split: str) -> Any:
    from emotive_core.data.carla import CarlaEvent3D

    return CarlaEvent3D(root, split)


def _val_subset(dataset: Any, n: int) -> list[int]:
    total = len(dataset)
    if n <= 0 or total == 0:
        return []
    if n >= total:
        return list(range(total))
    return sorted({int(i) for i in np.linspace(0, total - 1, n).round()})


@torch.no_grad()
def validate(model: nn.Module, dataset: SampleDataset, indices: Sequence[int], device: torch.device,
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


# ------------------------------------------------------------------------------------------ logs
def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, restval="")
    w.writeheader()
    w.writerows(rows)
    with atomic_write(path) as tmp:
        tmp.write_text(buf.getvalue())


def _parse_number(v: str | None) -> int | float:
    if v in ("", None):
        return math.nan
    try:
        return int(v)
    except ValueError:
        return float(v)


def _read_csv(path: Path, max_step: int) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            row: dict[str, Any] = {k: _parse_number(v) for k, v in r.items()}
            if row["step"] <= max_step:
                rows.append(row)
    return rows


def _smooth(y: np.ndarray, k: int) -> np.ndarray:
    if k <= 1 or y.size < k:
        return y
    c = np.cumsum(np.insert(y, 0, 0.0))
    head = c[1:k] / np.arange(1, k)
    return np.concatenate([head, (c[k:] - c[:-k]) / k])


def _write_logs(out: Path, train_rows: list[dict[str, Any]], val_rows: list[dict[str, Any]],
                summary: dict[str, Any], smooth: int, lambda_t: float) -> None:
    from emotive_core.viz import save_loss_curves

    _write_csv(out / "train_log.csv", train_rows)
    if val_rows:
        _write_csv(out / "val_log.csv", val_rows)
    with atomic_write(out / "log.json") as tmp:
        tmp.write_text(json.dumps({**summary, "validation": val_rows}, indent=2, default=float))
    if train_rows:
        steps = np.array([r["step"] for r in train_rows])
        curves: dict[str, tuple[Sequence[float], Sequence[float]]] = {}
        loss = np.array([r["loss"] for r in train_rows], dtype=np.float64)
        curves["loss"] = (steps, loss)
        if smooth > 1 and loss.size > smooth:
            curves[f"loss (mean of {smooth})"] = (steps, _smooth(loss, smooth))
        def column(key: str) -> np.ndarray:
            return np.array([r.get(key, math.nan) for r in train_rows], dtype=np.float64)

        for key in ("flow", "mid", "flow_taus", "views"):
            if f"loss_{key}" in train_rows[-1]:
                curves[f"L_{key}"] = (steps, _smooth(column(f"loss_{key}"), smooth))
        if "loss_temporal" in train_rows[-1]:
            lam = float(lambda_t)
            curves["lambda_t * L_t"] = (steps, _smooth(lam * column("loss_temporal"), smooth))
        panels: dict[str, tuple[Sequence[float], Sequence[float]]] = {}
        if "loss_epe" in train_rows[-1]:
            panels[f"training EPE (px, mean of {smooth})"] = (steps, _smooth(column("loss_epe"), smooth))
        for k, label in (("epe", "validation EPE (px)"), ("log_mid", "validation log-mid")):
            if val_rows and k in val_rows[-1]:
                panels[label] = ([r["step"] for r in val_rows], [r[k] for r in val_rows])
        save_loss_curves(out / "loss_curve.png", curves, panels)


# ------------------------------------------------------------------------------------------ Ctrl-C
def _catch_sigint() -> tuple[threading.Event, Any]:
    """(flag, restore): the first SIGINT sets `flag` (training stops after the current step and
    saves) and hands SIGINT back to the previous handler, so a second Ctrl-C interrupts at once.
    Outside the main thread nothing is installed."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        return flag, lambda: None
    previous = signal.getsignal(signal.SIGINT)

    def on_sigint(signum: int, frame: Any) -> None:
        flag.set()
        signal.signal(signal.SIGINT, previous)
        print("emotive-train: Ctrl-C: stopping after this step and saving (Ctrl-C again to abort)",
              file=sys.stderr, flush=True)

    signal.signal(signal.SIGINT, on_sigint)
    return flag, lambda: signal.signal(signal.SIGINT, previous)


# ------------------------------------------------------------------------------------------ checkpoints
def _save(out: Path, model: nn.Module, cfg: TrainConfig, opt: torch.optim.Optimizer,
          sched: torch.optim.lr_scheduler.LRScheduler, step: int, elapsed_s: float, final: bool,
          train_size: tuple[int, int] | None = None) -> Path:
    """`checkpoint_last.pt` (weights + resume state) and, when `final`, `model.pt` (weights only),
    atomically, with the model engineer's `save_checkpoint` (both load with `Emotive.from_checkpoint`)."""
    from emotive_core.model.inference import save_checkpoint

    net = _unwrap(model)
    state: dict[str, Any] = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                             "step": int(step),
                             "elapsed_s": float(elapsed_s), "train_config": cfg.to_dict(),
                             "torch_rng": torch.get_rng_state()}
    if next(net.parameters()).is_cuda:
        state["cuda_rng"] = torch.cuda.get_rng_state()
    info = {"step": int(step), "elapsed_s": float(elapsed_s), "train_config": cfg.to_dict()}
    if train_size is not None:  # (H, W) of the training inputs: `input_scale: auto` of the node reads it
        info["train_size"] = [int(train_size[0]), int(train_size[1])]
    path = out / CHECKPOINT
    save_checkpoint(path, net, extra={**info, "train_state": state})
    if final:
        save_checkpoint(out / MODEL_FILE, net, extra=info)
    return path


def _load_train_state(path: Path) -> dict[str, Any]:
    """`{"model": state_dict, optimizer, scheduler, step, elapsed_s, train_config, torch_rng}`."""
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


# ------------------------------------------------------------------------------------------ training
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
          unlabelled_weight: float = 1.0) -> TrainResult:
    """Train `cfg` into `out_dir`. Data: `train_set` / `val_set` (indexable datasets of `Sample`) or
    `data_root` (CarlaEvent3D layout, splits `cfg.data.train_split` / `val_split`).

    `steps` overrides `cfg.optim.steps` (the OneCycle length); `stop_at` stops at that global step
    (checkpoint saved) so that a `resume=True` call continues exactly; `max_minutes` is a wall-clock
    budget for this call (stop cleanly, save). `unlabelled`: recordings whose self-supervised
    contrast-maximisation loss (one random 100 ms window per step, emotive_core/unsupervised) is added
    with `unlabelled_weight`. Returns a `TrainResult`.
    """
    t_begin = time.monotonic()
    if steps is not None:
        cfg = dataclasses.replace(cfg, optim=dataclasses.replace(cfg.optim, steps=int(steps)))
    if cfg.run.threads:
        torch.set_num_threads(int(cfg.run.threads))
    env = init_distributed(device)
    out = Path(out_dir)
    ckpt_path = out / CHECKPOINT
    state: dict[str, Any] | None = None
    if resume and ckpt_path.exists():
        state = _load_train_state(ckpt_path)
        saved = TrainConfig.from_dict(state["train_config"])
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
    val_idx = _val_subset(val_set, cfg.data.val_samples) if val_set is not None else []
    unl = None
    if unlabelled:
        from emotive_core.unsupervised.training import WindowSampler, open_recording, self_supervised_loss

        unl = WindowSampler([open_recording(p, hold_back=False) for p in unlabelled], seed + env.rank)

    # ---- model, optimiser (same seed on every rank; DDP also broadcasts rank 0's parameters)
    from emotive_core.model.emotive import EmotiveNet

    seed_everything(seed)
    model: nn.Module = EmotiveNet(cfg.model).to(env.device)
    opt, sched = build_optimizer(model, cfg.optim)
    step, elapsed_before = 0, 0.0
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
    train_rows = _read_csv(out / "train_log.csv", step) if state is not None else []
    val_rows = _read_csv(out / "val_log.csv", step) if state is not None else []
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
            _save(out, model, cfg, opt, sched, step, elapsed_before + time.monotonic() - t_begin, final,
                  train_size)
            _write_logs(out, train_rows, val_rows, summary(), max(1, cfg.run.log_every),
                        float(cfg.loss.get("lambda_t", LAMBDA_T)))

    stopped = step >= stop_at
    train_size: tuple[int, int] | None = None
    interrupt, restore_sigint = _catch_sigint()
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
                if unl is not None:
                    u_batch, u_events = unl.sample(_unwrap(model).cfg, env.device)
                    u_loss, u_parts = self_supervised_loss(model, u_batch, u_events)
                    loss = loss + float(unlabelled_weight) * u_loss
                    parts = {**parts, **u_parts}
                if not torch.isfinite(loss):
                    raise TrainError(f"step {step + 1}: the loss is {float(loss)}; parts {parts}")
                opt.zero_grad(set_to_none=True)
                loss.backward()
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
                if budget_s is not None and _any_rank(over, env) and step < stop_at:
                    reason = "time_budget"
                    stopped = True
                if _any_rank(interrupt.is_set(), env):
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
                       net=_unwrap(model))


# ------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="emotive-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="training YAML (sections model/optim/loss/data/run) or a "
                                                   "bundled name such as train_cpu_small")
    p.add_argument("--data", default=None,
                   help="dataset root in the CarlaEvent3D layout (overrides data.root)")
    p.add_argument("--out", default="out/train", help="output folder (checkpoints, logs, curves)")
    p.add_argument("--resume", action="store_true", help=f"continue from OUT/{CHECKPOINT}")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="wall-clock budget of this call; stop cleanly and save")
    p.add_argument("--steps", type=int, default=None, help="total optimiser steps (OneCycle length)")
    p.add_argument("--stop-at", type=int, default=None, help="stop at this global step (resume later)")
    p.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: CUDA if available)")
    p.add_argument("--seed", type=int, default=None, help="overrides run.seed")
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (overrides run.threads)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value (YAML), e.g. --set model.variant=uniform (repeatable)")
    p.add_argument("--unlabelled", nargs="+", default=None, metavar="REC",
                   help="recordings without labels: add their self-supervised contrast-maximisation loss")
    p.add_argument("--unlabelled-weight", type=float, default=1.0,
                   help="weight of that loss beside the supervised one (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = apply_overrides(TrainConfig.from_yaml(args.config), args.set)
        run = cfg.run
        if args.seed is not None:
            run = dataclasses.replace(run, seed=args.seed)
        if args.threads is not None:
            run = dataclasses.replace(run, threads=args.threads)
        cfg = dataclasses.replace(cfg, run=run)
        res = train(cfg, args.out, data_root=args.data, resume=args.resume, max_minutes=args.max_minutes,
                    steps=args.steps, stop_at=args.stop_at, device=args.device, progress=not args.no_progress,
                    unlabelled=args.unlabelled, unlabelled_weight=args.unlabelled_weight)
    except EmotiveError as exc:
        print(f"emotive-train: error: {exc}", file=sys.stderr)
        return 2
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"emotive-train: stopped at step {res.step} ({res.stop_reason}), "
              f"last loss {res.last_loss:.4g}, "
              f"{res.elapsed_s:.0f} s; checkpoint {res.checkpoint}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
