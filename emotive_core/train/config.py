"""The training configuration: one YAML with sections `model`, `optim`, `loss`, `data`, `run`.

Each section is a dataclass; unknown sections or keys raise `TrainError` naming them. A config
stored in a checkpoint by an earlier version loads with `TrainConfig.from_stored` (the one rule
of `model.config.upgrade_stored`: keys removed since are dropped, keys added since take the
values it ran with).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from emotive_core.data.loader import AugmentConfig
from emotive_core.errors import EmotiveError
from emotive_core.model.config import CONFIG_DIR, ModelConfig, upgrade_stored
from emotive_core.model.losses import GAMMA, LAMBDA_T, TIME_GRID

SECTIONS = ("model", "optim", "loss", "data", "run")
#: keys of each section that earlier versions stored and this one removed (training never read them)
REMOVED_KEYS: dict[str, frozenset[str]] = {"data": frozenset({"generate"})}


class TrainError(EmotiveError):
    """Bad training configuration, data or out-dir state; the message names what is wrong."""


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


def _number(section: str, name: str, value: Any) -> float:
    """`value` as a float (PyYAML reads "1e-3", no dot, as a string: any number spelling is taken)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TrainError(f"{section}.{name}={value!r}; expected a number") from None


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
    anneal_strategy: Literal["linear", "cos"] = "linear"  # RAFT
    div_factor: float = 25.0  # torch default: initial lr = lr / 25
    final_div_factor: float = 1e4  # torch default
    clip_grad_norm: float = 1.0  # RAFT; <= 0 disables clipping

    def __post_init__(self) -> None:
        for name in ("lr", "weight_decay", "eps", "pct_start", "div_factor", "final_div_factor",
                     "clip_grad_norm"):
            setattr(self, name, _number("optim", name, getattr(self, name)))
        self.betas = (float(self.betas[0]), float(self.betas[1]))
        if not isinstance(self.steps, int) or self.steps < 1:
            raise TrainError(f"optim.steps={self.steps!r}; expected a positive integer")
        if not self.lr > 0:
            raise TrainError(f"optim.lr={self.lr}; expected > 0")
        if not 0.0 < self.pct_start < 1.0:
            raise TrainError(f"optim.pct_start={self.pct_start}; expected in (0, 1)")
        if self.anneal_strategy not in ("linear", "cos"):
            raise TrainError(f"optim.anneal_strategy={self.anneal_strategy!r}; expected 'linear' or 'cos'")


@dataclass(frozen=True)
class LossConfig:
    """Keywords of `model.losses.emotive_loss` (defaults: the paper's, as there; ranges are checked
    there) plus `intermediate`: also supervise T(tau) where the data has ground truth at tau."""

    gamma: float = GAMMA  # weight gamma^(N-k) of refinement k of N (paper silent: RAFT's 0.8)
    lambda_t: float = LAMBDA_T  # weight of L_t (section 3.5)
    time_grid: int = TIME_GRID  # taus of L_t
    lt_reduction: str = "sum"  # L_t over the map: "sum" (section 3.5's L1 norm) or "mean"
    mid_weight: float = 1.0  # weight of L_depth (section 3.5: unweighted)
    view_weight: float = 0.0  # our per-view term (0: the paper)
    mid_min_motion: float = 0.0  # px; our motion weights of the M terms (0: the paper, unweighted)
    intermediate: bool = True

    def __post_init__(self) -> None:
        for name in ("gamma", "lambda_t", "mid_weight", "view_weight", "mid_min_motion"):
            object.__setattr__(self, name, _number("loss", name, getattr(self, name)))
        if not isinstance(self.time_grid, int) or isinstance(self.time_grid, bool):
            raise TrainError(f"loss.time_grid={self.time_grid!r}; expected an integer")
        if not isinstance(self.intermediate, bool):
            raise TrainError(f"loss.intermediate={self.intermediate!r}; expected true or false")

    def keywords(self) -> dict[str, Any]:
        """The `emotive_loss` keywords (every field but `intermediate`)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "intermediate"}


@dataclass
class DataConfig:
    """Where the data is and how it is batched (the data itself: `emotive-generate`, see the configs)."""

    root: str | None = None
    train_split: str = "train"
    val_split: str = "val"
    batch_size: int = 2  # per process
    num_workers: int = 0
    val_samples: int = 16  # validation uses this many samples, evenly spread over the val split
    augment: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise TrainError(f"data.batch_size={self.batch_size!r}; expected a positive integer")
        if self.num_workers < 0 or self.val_samples < 0:
            raise TrainError("data.num_workers and data.val_samples must be >= 0")
        AugmentConfig.from_dict(self.augment)  # validate early


@dataclass
class RunConfig:
    """Seeding, cadence (in optimiser steps) and the GRU refinements in training and validation."""

    seed: int = 0
    checkpoint_every: int = 1000
    val_every: int = 1000  # 0 disables periodic validation (it still runs at the end if a val set exists)
    log_every: int = 10  # progress-bar refresh and curve smoothing window
    iters: int | None = None  # None (null): the model's `model.iters`, resolved by the network itself
    threads: int | None = None  # torch.set_num_threads (None: leave torch's default)
    find_unused_parameters: bool = False  # DDP

    def __post_init__(self) -> None:
        if self.iters is not None and (
            not isinstance(self.iters, int) or isinstance(self.iters, bool) or self.iters < 1
        ):
            raise TrainError(f"run.iters={self.iters!r}; expected a positive integer or null (model.iters)")


@dataclass
class TrainConfig:
    """The whole YAML: sections `model` (ModelConfig), `optim`, `loss`, `data`, `run`."""

    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    run: RunConfig = field(default_factory=RunConfig)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """From a mapping; unknown sections or keys raise TrainError naming them."""
        return cls._build(data, ModelConfig.from_dict)

    @classmethod
    def from_stored(cls, data: Mapping[str, Any]) -> TrainConfig:
        """From a config stored in a checkpoint, perhaps by an earlier version (`upgrade_stored`)."""
        sections = dict(cls._check_sections(data))
        for name, removed in REMOVED_KEYS.items():
            sections[name] = upgrade_stored(sections.get(name) or {}, {}, removed)
        return cls._build(sections, ModelConfig.from_stored)

    @staticmethod
    def _check_sections(data: Any) -> Mapping[str, Any]:
        if not isinstance(data, Mapping):
            raise TrainError(f"training config must be a mapping, got {type(data).__name__}")
        unknown = sorted(set(data) - set(SECTIONS))
        if unknown:
            raise TrainError(f"unknown config sections {unknown}; known: {', '.join(sorted(SECTIONS))}")
        return data

    @classmethod
    def _build(cls, data: Mapping[str, Any], model_from: Any) -> TrainConfig:
        data = cls._check_sections(data)
        try:
            model = model_from(dict(data.get("model") or {}))
        except EmotiveError as exc:
            raise TrainError(f"config section 'model': {exc}") from exc
        return cls(model=model, optim=_from_mapping(OptimConfig, data.get("optim"), "optim"),
                   loss=_from_mapping(LossConfig, data.get("loss"), "loss"),
                   data=_from_mapping(DataConfig, data.get("data"), "data"),
                   run=_from_mapping(RunConfig, data.get("run"), "run"))

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> TrainConfig:
        """Load a YAML file; a bundled name (`train_cpu_small`) is looked up in emotive_core/configs."""
        p = Path(path)
        if not p.exists():
            bundled = CONFIG_DIR / f"{path}.yaml"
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
        return {"model": self.model.to_dict(), "optim": optim, "loss": dataclasses.asdict(self.loss),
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
