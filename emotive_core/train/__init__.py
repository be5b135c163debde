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

Read top-down: `config.py` (the YAML schema), `distributed.py` (DDP), `step.py` (optimiser,
batch, loss), `validation.py`, `logs.py`, `checkpoints.py`, `interrupt.py` (Ctrl-C), `loop.py`
(`train`), `cli.py` (`main`).
"""

from emotive_core.train.checkpoints import CHECKPOINT, MODEL_FILE
from emotive_core.train.cli import build_parser, main
from emotive_core.train.config import (
    DataConfig,
    LossConfig,
    OptimConfig,
    RunConfig,
    TrainConfig,
    TrainError,
    apply_overrides,
)
from emotive_core.train.distributed import DistEnv, init_distributed
from emotive_core.train.loop import TrainResult, train
from emotive_core.train.step import build_optimizer, compute_loss, split_batch
from emotive_core.train.validation import validate

__all__ = [
    "CHECKPOINT",
    "MODEL_FILE",
    "TrainError",
    "OptimConfig",
    "LossConfig",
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
    "validate",
    "train",
    "build_parser",
    "main",
]
