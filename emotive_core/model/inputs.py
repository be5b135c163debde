"""Events -> model inputs (numpy), and batching to tensors.

Inputs stay at sensor resolution; `EmotiveNet` pads H and W to multiples of 8 itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from emotive_core.errors import EmotiveError
from emotive_core.events import check_sensor_size
from emotive_core.model.config import ModelConfig
from emotive_core.representations import GridMap, density_map, event_voxel, event_voxel_and_kymograph


class InputsError(EmotiveError):
    """Windows or batches that cannot form model inputs (bad window, mixed sensor sizes, empty batch)."""


@dataclass
class ModelInputs:
    """One sample: voxels `[num_bins, H, W]`, kymographs `[T_k, W]` / `[T_k, H]`, density
    `[N_a, ceil(H/8), ceil(W/8)]` (None where the variant needs none); window start and length in us."""

    voxel_prev: np.ndarray | None
    voxel_curr: np.ndarray
    kymo_x: np.ndarray | None
    kymo_y: np.ndarray | None
    density: np.ndarray | None
    sensor_size: tuple[int, int]
    t_start_us: int
    window_us: int


def _in_window(events: np.ndarray, t0: int, t1: int) -> np.ndarray:
    """Events with `t0 <= t < t1` (any order); others are left out."""
    t = events["t"]
    if len(t) == 0 or (int(t.min()) >= t0 and int(t.max()) < t1):
        return events  # the usual case (a windower's window): no mask, no copy
    return events[(t >= t0) & (t < t1)]


def prepare_inputs(
    events_prev: np.ndarray,
    events_curr: np.ndarray,
    sensor_size: tuple[int, int],
    t_start_us: int,
    window_us: int,
    cfg: ModelConfig,
    with_prev: bool = True,
    grid: GridMap | None = None,
) -> ModelInputs:
    """Representations of the previous window `[t0 - dt, t0)` and the current window `[t0, t0 + dt)`.

    events_*: `EVENT_DTYPE` arrays (events outside their window are left out); sensor_size (H, W);
    t_start_us = t0, window_us = dt (us). The spatial branch sees both voxels, the temporal branch
    the kymograph of the current window (docs/design-choices.md, windows). with_prev=False leaves
    `voxel_prev` None (the streaming predictor reuses the previous window's voxel). grid: the events
    are on `grid.sensor_size` and the inputs are built on `sensor_size` = `grid.size` (input_scale).
    """
    height, width = check_sensor_size(sensor_size)
    t0, dt = int(t_start_us), int(window_us)
    if dt <= 0:
        raise InputsError(f"window_us={window_us}; expected > 0 us")
    curr = _in_window(events_curr, t0, t0 + dt)
    size = (height, width)
    vp = None
    if with_prev:
        vp = event_voxel(_in_window(events_prev, t0 - dt, t0), size, t0 - dt, t0, cfg.num_bins, grid=grid)
    kx = ky = dens = None
    if not cfg.temporal:
        vc = event_voxel(curr, size, t0, t0 + dt, cfg.num_bins, grid=grid)
    else:
        # one pass over the current window for its voxel, kymograph and sub-block counts
        want_counts = cfg.variant == "emotive"
        vc, kymo = event_voxel_and_kymograph(
            curr,
            size,
            t0,
            t0 + dt,
            voxel_bins=cfg.num_bins,
            kymograph_bins=cfg.kymo_bins,
            sigma_bins=cfg.kymo_sigma,
            num_subblocks=cfg.num_anchors if want_counts else None,
            grid=grid,
        )
        kx, ky = kymo.kx, kymo.ky
        if want_counts:
            assert kymo.counts_x is not None and kymo.counts_y is not None  # num_subblocks was given
            dens = density_map(kymo.counts_x, kymo.counts_y, 8)
    return ModelInputs(vp, vc, kx, ky, dens, size, t0, dt)


def collate(samples: Sequence[ModelInputs]) -> dict[str, Tensor]:
    """Stack samples of one sensor size into a batch dict of float32 tensors (keys as `EmotiveNet`)."""
    if not samples:
        raise InputsError("collate: no samples")
    sizes = {s.sensor_size for s in samples}
    if len(sizes) != 1:
        raise InputsError(f"collate: samples have different sensor sizes {sorted(sizes)}")
    out: dict[str, Tensor] = {}
    for key in ("voxel_prev", "voxel_curr", "kymo_x", "kymo_y", "density"):
        values = [getattr(s, key) for s in samples]
        if all(v is None for v in values):
            continue
        if any(v is None for v in values):
            raise InputsError(f"collate: {key} is missing in some samples but not in others")
        out[key] = torch.from_numpy(np.stack(values).astype(np.float32, copy=False))
    return out
