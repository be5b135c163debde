"""Self-supervised training windows from unlabelled recordings, shared by `emotive-adapt` and
`emotive-train --unlabelled`: loading and splitting recordings, sampling windows, the loss of a net."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from emotive_core.errors import EmotiveError
from emotive_core.model.config import ModelConfig
from emotive_core.model.inputs import collate, prepare_inputs
from emotive_core.representations import grid_map
from emotive_core.unsupervised.loss import cmax_loss
from emotive_core.unsupervised.score import auto_input_scale
from emotive_core.unsupervised.warp import event_coordinates
from emotive_core.unsupervised.windows import (
    HELD_BACK_FRACTION,
    WINDOW_US,
    held_back_split,
    load_events,
    window_events,
    window_starts,
)

#: at most this many events of a window (evenly spaced in time) enter the loss (design choice: CPU cost)
MAX_LOSS_EVENTS = 10_000


class UnlabelledDataError(EmotiveError):
    """A recording too short to train on (and, when asked, to hold a part back)."""


@dataclass
class Recording:
    """A loaded recording with its training window-start range and held-back window starts (us)."""

    name: str
    path: str
    events: np.ndarray
    size: tuple[int, int]
    scale: float
    train_t0: tuple[int, int]
    held_back: list[int]


def open_recording(
    path: str | os.PathLike[str],
    sensor_size: tuple[int, int] | None = None,
    hold_back: bool = True,
    window_us: int = WINDOW_US,
) -> Recording:
    """Load `path`; training windows start in `[t_first + dt, t_split - dt]` and the held-back
    windows from `t_split` on (`hold_back`, the last `HELD_BACK_FRACTION`), else the whole recording."""
    events, size = load_events(path, sensor_size)
    if events.size == 0:
        raise UnlabelledDataError(f"{path}: the recording has no events")
    t_first, t_last = int(events["t"][0]), int(events["t"][-1])
    t_split = held_back_split(events) if hold_back else t_last
    lo, hi = t_first + window_us, t_split - window_us
    held = window_starts(t_split, t_last, window_us) if hold_back else []
    if hi < lo or (hold_back and not held):
        raise UnlabelledDataError(
            f"{path}: {(t_last - t_first) / 1e6:.2f} s is too short to train on "
            + (f"{1 - HELD_BACK_FRACTION:.0%} and hold back {HELD_BACK_FRACTION:.0%} " if hold_back else "")
            + f"in {window_us / 1e3:g} ms windows (plus the one before)"
        )
    return Recording(Path(path).stem, str(path), events, size, auto_input_scale(size), (lo, hi), held)


def window_batch(
    cfg: ModelConfig, rec: Recording, t0: int, window_us: int = WINDOW_US
) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """Model inputs of one window at the recording's input scale, and its events for the loss (at most
    `MAX_LOSS_EVENTS`): `xy` in px of the input grid (pixel centres: `(x + 0.5) s - 0.5`), `tau` in [0, 1]."""
    prev, curr = window_events(rec.events, t0, window_us)
    grid = None if rec.scale == 1.0 else grid_map(rec.size, rec.scale)
    size = rec.size if grid is None else grid.size
    batch = collate([prepare_inputs(prev, curr, size, t0, window_us, cfg, grid=grid)])
    if len(curr) > MAX_LOSS_EVENTS:
        curr = curr[np.linspace(0, len(curr) - 1, MAX_LOSS_EVENTS).round().astype(np.intp)]
    xy, tau = event_coordinates(curr, t0, window_us)
    return batch, ((xy + 0.5) * rec.scale - 0.5, tau)


class WindowSampler:
    """Random training windows (uniform over recordings, then over start times) of `recordings`."""

    def __init__(self, recordings: Sequence[Recording], seed: int = 0) -> None:
        if not recordings:
            raise UnlabelledDataError("no unlabelled recordings")
        self.recordings = list(recordings)
        self.rng = np.random.default_rng(seed)

    def sample(
        self, cfg: ModelConfig, device: torch.device | str = "cpu"
    ) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """One window's model inputs and loss events (on `device`)."""
        rec = self.recordings[int(self.rng.integers(len(self.recordings)))]
        t0 = int(self.rng.integers(rec.train_t0[0], rec.train_t0[1] + 1))
        batch, (xy, tau) = window_batch(cfg, rec, t0)
        return {k: v.to(device) for k, v in batch.items()}, (xy.to(device), tau.to(device))


def self_supervised_loss(
    net: torch.nn.Module, batch: dict[str, torch.Tensor], events: tuple[torch.Tensor, torch.Tensor]
) -> tuple[torch.Tensor, dict[str, float]]:
    """`cmax_loss` of the last refinement of `net(batch)` (design choice: the loss costs more than the
    network on CPU; the GRU state still carries the gradient to every refinement)."""
    out = net(batch, all_outputs=False)[-1]
    return cmax_loss(out, [events])
