"""`ModelConfig`: every hyper-parameter of the EMoTive network, with the paper's values as defaults."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from emotive_core.errors import EmotiveError
from emotive_core.io_utils import atomic_write
from emotive_core.representations.kymograph import DEFAULT_SIGMA_BINS

VARIANTS = ("emotive", "uniform", "spatial")
NORMS = ("instance", "batch", "group", "none")
#: where the temporal lookup of a key time in sub-block n samples volume n (sec. 3.3.2, eq. 4):
#: "centres" at `T(c_n) - T(c_1)` (the offset between the block centres `c_n = (n - 1/2) / N_a`
#: that the volume correlates), "key_time" at `T(n / N_a)` (the first checkpoints; overshoots by T(1/N_a))
TEMPORAL_OFFSETS = ("centres", "key_time")
#: key times in sub-block 1, which has no volume (eq. 4: n = 2..N_a): "zeros" (an empty lookup, the first
#: checkpoints), "remap" (look them up in volume 2), "exclude" (select the key sub-blocks among 2..N_a)
FIRST_BLOCKS = ("zeros", "remap", "exclude")
#: fields added after the first checkpoints: a stored config without them was trained with these values
LEGACY_VALUES: dict[str, Any] = {"temporal_offset": "key_time", "first_block": "zeros"}
#: fields that earlier versions stored and this one removed (the network never read them)
REMOVED_FIELDS: frozenset[str] = frozenset({"window_us", "extra"})


def upgrade_stored(
    data: Mapping[str, Any], added: Mapping[str, Any], removed: frozenset[str]
) -> dict[str, Any]:
    """The one rule for a config section stored by an earlier version (a checkpoint's): fields
    added since take `added` (the values it ran with), fields removed since are dropped; every other
    key is kept, so an unknown one is still refused by the section's loader."""
    return {**added, **{k: v for k, v in data.items() if k not in removed}}


class ConfigError(EmotiveError):
    """A model configuration field is unknown, of the wrong type or out of range."""


@dataclass
class ModelConfig:
    """Hyper-parameters of `EmotiveNet` (paper section 3 and supplementary).

    Feature dims follow RAFT/E-RAFT's BasicEncoder (64/96/128 stages, 256-d features,
    128-d hidden and context); with them the paper configuration has about 5.6 M parameters.
    """

    variant: str = "emotive"  # "emotive" (density-aware), "uniform" (UniForm row), "spatial" (E-RAFT-like)
    num_bins: int = 7  # B, voxel bins per window (supplementary)
    kymo_bins: int = 120  # T_k, kymograph bins per window (ablation optimum)
    kymo_sigma: float = DEFAULT_SIGMA_BINS  # Gaussian sigma, kymograph bins: the paper's 10 (fidelity.md)
    num_anchors: int = 6  # N_a, temporal sub-blocks
    degree: int = 3  # p
    num_ctrl: int = 5  # N_c
    corr_radius: int = 4  # r
    corr_levels: int = 2  # spatial and temporal pyramid levels
    iters: int = 6  # GRU refinements (supplementary)
    # feature dims (RAFT BasicEncoder / BasicUpdateBlock)
    encoder_dims: tuple[int, int, int] = (64, 96, 128)
    feature_dim: int = 256  # D_s
    hidden_dim: int = 128
    context_dim: int = 128
    temporal_encoder_dims: tuple[int, int, int] = (32, 48, 64)
    temporal_dim: int = 128  # D_t
    corr_dims: tuple[int, int] = (256, 192)  # motion encoder, spatial-cost branch
    temporal_corr_dims: tuple[int, int] = (128, 64)  # motion encoder, temporal-cost branch
    ctrl_dims: tuple[int, int] = (128, 64)  # motion encoder, control-point branch
    head_dim: int = 256  # dP and mask heads
    feature_norm: str = "instance"
    context_norm: str = "batch"
    dropout: float = 0.0
    density_norm: str = "max"  # "max" (per-pixel D_s / max_n D_s before the softmax) or "none" (raw D_s)
    # Sec. 3.3.1 weights = softmax(D_s / density_temperature) (paper: no scale, 1). Non-unit NURBS weights
    # cost linear precision, and M is a ratio of derivatives: see docs/design-choices.md for the floor.
    density_temperature: float = 1.0
    mid_eps: float = 1e-4  # px^2 (full res), pulls M towards 1 where motion is tiny (design-choices)
    # Sec. 3.4 / Alg. 1 fuses the views by their mean (default); "lsq" fits M_i - 1 = s tau_i (our option)
    mid_fusion: str = "mean"
    temporal_offset: str = "centres"  # see TEMPORAL_OFFSETS
    first_block: str = "exclude"  # see FIRST_BLOCKS (paper silent; the 2,000-step table, docs/fidelity.md)

    def __post_init__(self) -> None:
        for name in ("encoder_dims", "temporal_encoder_dims", "corr_dims", "temporal_corr_dims", "ctrl_dims"):
            setattr(self, name, tuple(int(v) for v in getattr(self, name)))
        self.validate()

    # -- derived -----------------------------------------------------------------------------------
    @property
    def temporal(self) -> bool:
        """True when the temporal (kymograph) branch exists."""
        return self.variant != "spatial"

    @property
    def traj_degree(self) -> int:
        """Degree of the trajectory: 1 (linear) for the spatial variant, else `degree`."""
        return 1 if self.variant == "spatial" else self.degree

    @property
    def traj_ctrl(self) -> int:
        """Control points of the trajectory: 2 (0 and the flow) for the spatial variant, else `num_ctrl`."""
        return 2 if self.variant == "spatial" else self.num_ctrl

    # -- checks ------------------------------------------------------------------------------------
    def validate(self) -> None:
        """Raise `ConfigError` naming the first field out of range."""
        if self.variant not in VARIANTS:
            raise ConfigError(f"variant={self.variant!r}; expected one of {VARIANTS}")
        positive = (
            "num_bins",
            "kymo_bins",
            "num_anchors",
            "degree",
            "num_ctrl",
            "corr_levels",
            "iters",
            "feature_dim",
            "hidden_dim",
            "context_dim",
            "temporal_dim",
            "head_dim",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name}={value!r}; expected a positive integer")
        if self.corr_radius < 0:
            raise ConfigError(f"corr_radius={self.corr_radius}; expected >= 0")
        for name in ("feature_norm", "context_norm"):
            if getattr(self, name) not in NORMS:
                raise ConfigError(f"{name}={getattr(self, name)!r}; expected one of {NORMS}")
        if self.temporal:
            if self.num_ctrl < self.degree + 1:
                raise ConfigError(f"num_ctrl={self.num_ctrl} must be >= degree + 1 = {self.degree + 1}")
            if self.num_ctrl > self.num_anchors:
                raise ConfigError(
                    f"num_ctrl={self.num_ctrl} key times need num_anchors >= num_ctrl, "
                    f"got num_anchors={self.num_anchors}"
                )
            if self.kymo_bins % self.num_anchors:
                raise ConfigError(
                    f"kymo_bins={self.kymo_bins} must be a multiple of num_anchors={self.num_anchors}"
                )
            if self.num_anchors < 2:
                raise ConfigError(f"num_anchors={self.num_anchors}; the temporal volumes need >= 2")
        if self.temporal_offset not in TEMPORAL_OFFSETS:
            raise ConfigError(f"temporal_offset={self.temporal_offset!r}; expected one of {TEMPORAL_OFFSETS}")
        if self.first_block not in FIRST_BLOCKS:
            raise ConfigError(f"first_block={self.first_block!r}; expected one of {FIRST_BLOCKS}")
        if self.temporal and self.first_block == "exclude" and self.num_ctrl > self.num_anchors - 1:
            raise ConfigError(
                f"first_block='exclude' selects num_ctrl={self.num_ctrl} of the num_anchors - 1 = "
                f"{self.num_anchors - 1} sub-blocks 2..N_a; use 'remap' or more anchors"
            )
        if self.mid_fusion not in ("mean", "lsq"):
            raise ConfigError(f"mid_fusion={self.mid_fusion!r}; expected 'mean' or 'lsq'")
        if self.density_norm not in ("max", "none"):
            raise ConfigError(f"density_norm={self.density_norm!r}; expected 'max' or 'none'")
        if not (math.isfinite(self.density_temperature) and self.density_temperature > 0):
            raise ConfigError(f"density_temperature={self.density_temperature}; expected a finite value > 0")
        if not self.kymo_sigma > 0:
            raise ConfigError(f"kymo_sigma={self.kymo_sigma}; expected > 0 (kymograph bins)")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"dropout={self.dropout}; expected in [0, 1)")

    # -- (de)serialisation -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain dict of builtins (tuples as lists), safe for YAML and `torch.save(weights_only)`."""
        out = dataclasses.asdict(self)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Build from a dict; unknown keys raise `ConfigError` naming them."""
        if not isinstance(data, dict):
            raise ConfigError(f"model config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown model config keys {unknown}; known: {sorted(known)}")
        try:
            return cls(**data)
        except TypeError as exc:  # e.g. a tuple field given a scalar
            raise ConfigError(f"bad model config value: {exc}") from exc

    @classmethod
    def from_stored(cls, data: dict[str, Any]) -> ModelConfig:
        """`from_dict` for a config stored in a checkpoint (`upgrade_stored`): fields it lacks take
        `LEGACY_VALUES` (the behaviour it was trained with), not today's defaults; `REMOVED_FIELDS`
        are dropped."""
        if not isinstance(data, dict):
            raise ConfigError(f"model config must be a mapping, got {type(data).__name__}")
        return cls.from_dict(upgrade_stored(data, LEGACY_VALUES, REMOVED_FIELDS))

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> ModelConfig:
        """Load a YAML file (a mapping, optionally under a top-level `model:` key)."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"cannot read model config {path}: {exc}") from exc
        if isinstance(data, dict) and set(data) == {"model"}:
            data = data["model"]
        try:
            return cls.from_dict(data or {})
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from exc

    def to_yaml(self, path: str | os.PathLike[str]) -> None:
        """Write atomically as YAML."""
        with atomic_write(path) as tmp:
            tmp.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


def load_config(spec: ModelConfig | dict[str, Any] | str | os.PathLike[str] | None) -> ModelConfig:
    """A `ModelConfig` from a config, a dict, a YAML path or a bundled name ("emotive", "uniform", ...)."""
    if spec is None:
        return ModelConfig()
    if isinstance(spec, ModelConfig):
        return spec
    if isinstance(spec, dict):
        return ModelConfig.from_dict(spec)
    path = Path(spec)
    if not path.exists() and (CONFIG_DIR / f"{spec}.yaml").exists():
        path = CONFIG_DIR / f"{spec}.yaml"
    if not path.exists():
        raise ConfigError(f"model config {spec!s} is neither a file nor a bundled config in {CONFIG_DIR}")
    return ModelConfig.from_yaml(path)
