"""Multi-process training with `torchrun` (PyTorch DDP: gloo on CPU, nccl on CUDA): this process's
place in the run, the process group, and the collectives the loop needs."""

from __future__ import annotations

import datetime
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeAlias, cast

import torch
import torch.distributed as dist
from torch import nn

from emotive_core.train.config import TrainError

if TYPE_CHECKING:
    from emotive_core.model.emotive import EmotiveNet

    #: what `train` trains: the network, wrapped by DDP when distributed
    TrainModel: TypeAlias = EmotiveNet | nn.parallel.DistributedDataParallel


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



def any_rank(flag: bool, env: DistEnv) -> bool:
    """True on every rank if `flag` is true on any rank (a collective in DDP)."""
    if not env.distributed:
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=env.device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def unwrap(model: TrainModel) -> EmotiveNet:
    """The network inside a `DistributedDataParallel` wrapper (or `model` itself)."""
    if isinstance(model, nn.parallel.DistributedDataParallel):
        return cast("EmotiveNet", model.module)  # DDP types it as any nn.Module; train() wraps an EmotiveNet
    return model
