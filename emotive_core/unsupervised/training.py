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
from emotive_core.events import slice_time
from emotive_core.model.config import ModelConfig
from emotive_core.model.inputs import collate, prepare_inputs
from emotive_core.model.weights import longer_side_input_scale
from emotive_core.representations import grid_map
from emotive_core.unsupervised.loss import WARPS, cmax_loss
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
#: probability that a training window is put through a random symmetry of the sensor and of time
#: (`augment_window`; design choice: off by default). Measured with `emotive-adapt`, 600 steps on each
#: of 7 real recordings, held-back blurred FWL: 0 was best on 4, 0.5 on 2 and 1 on 1 (faery, where
#: without it the net memorised the training windows' directions and missed the new held-back ones);
#: with every window transformed the small motions of evbench fell to zero flow (docs/unlabelled.md)
AUGMENT_PROBABILITY = 0.0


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
    input_scale: float | None = None,
) -> Recording:
    """Load `path`; training windows start in `[t_first + dt, t_split - dt]` and the held-back
    windows from `t_split` on (`hold_back`, the last `HELD_BACK_FRACTION`), else the whole recording;
    the network input's scale is `input_scale`, else `longer_side_input_scale` of the sensor."""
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
    scale = longer_side_input_scale(size) if input_scale is None else float(input_scale)
    return Recording(Path(path).stem, str(path), events, size, scale, (lo, hi), held)


def augment_window(
    events: np.ndarray,
    size: tuple[int, int],
    t0: int,
    window_us: int,
    flips: tuple[bool, bool, bool],
    reverse: bool,
) -> tuple[np.ndarray, tuple[int, int]]:
    """The events of `[t0 - dt, t0 + dt)` under a symmetry that maps event data to event data: the
    sensor's dihedral group (`flips` = flip x, flip y, then transpose, which swaps `size`) and time
    reversal about `t0` (`reverse`: `t -> 2 t0 - 1 - t`, polarity inverted, so the previous and the
    current window trade places and every motion is negated). Returns `(events sorted by t, (H, W))`."""
    dt = int(window_us)
    ev = slice_time(events, t0 - dt, t0 + dt, assume_sorted=True).copy()
    h, w = size
    if flips[0]:
        ev["x"] = w - 1 - ev["x"]
    if flips[1]:
        ev["y"] = h - 1 - ev["y"]
    if flips[2]:
        ev["x"], ev["y"] = ev["y"].copy(), ev["x"].copy()
        h, w = w, h
    if reverse:
        ev = ev[::-1].copy()
        ev["t"] = 2 * int(t0) - 1 - ev["t"]
        ev["p"] = 1 - ev["p"]
    return ev, (h, w)


def window_batch(
    cfg: ModelConfig,
    rec: Recording,
    t0: int,
    window_us: int = WINDOW_US,
    rng: np.random.Generator | None = None,
    augment: float = AUGMENT_PROBABILITY,
) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
    """Model inputs of one window at the recording's input scale, and its events for the loss (at most
    `MAX_LOSS_EVENTS`): `xy` in px of the input grid (pixel centres: `(x + 0.5) s - 0.5`), `tau` in [0, 1].
    With `rng`, the window is put through a random symmetry (`augment_window`) with probability `augment`."""
    events, size = rec.events, rec.size
    if rng is not None and augment > 0 and rng.random() < augment:
        flips = (bool(rng.integers(2)), bool(rng.integers(2)), bool(rng.integers(2)))
        events, size = augment_window(events, size, t0, window_us, flips, bool(rng.integers(2)))
    prev, curr = window_events(events, t0, window_us)
    grid = None if rec.scale == 1.0 else grid_map(size, rec.scale)
    size = size if grid is None else grid.size
    batch = collate([prepare_inputs(prev, curr, size, t0, window_us, cfg, grid=grid)])
    if len(curr) > MAX_LOSS_EVENTS:
        curr = curr[np.linspace(0, len(curr) - 1, MAX_LOSS_EVENTS).round().astype(np.intp)]
    xy, tau = event_coordinates(curr, t0, window_us)
    return batch, ((xy + 0.5) * rec.scale - 0.5, tau)


class WindowSampler:
    """Random training windows (uniform over recordings, then over start times) of `recordings`."""

    def __init__(
        self, recordings: Sequence[Recording], seed: int = 0, augment: float = AUGMENT_PROBABILITY
    ) -> None:
        if not recordings:
            raise UnlabelledDataError("no unlabelled recordings")
        self.recordings = list(recordings)
        self.rng = np.random.default_rng(seed)
        self.augment = float(augment)

    def sample(
        self, cfg: ModelConfig, device: torch.device | str = "cpu"
    ) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]:
        """One window's model inputs and loss events (on `device`)."""
        rec = self.recordings[int(self.rng.integers(len(self.recordings)))]
        t0 = int(self.rng.integers(rec.train_t0[0], rec.train_t0[1] + 1))
        batch, (xy, tau) = window_batch(cfg, rec, t0, rng=self.rng, augment=self.augment)
        return {k: v.to(device) for k, v in batch.items()}, (xy.to(device), tau.to(device))


def self_supervised_loss(
    net: torch.nn.Module,
    batch: dict[str, torch.Tensor],
    events: tuple[torch.Tensor, torch.Tensor],
    warps: Sequence[str] = WARPS,
) -> tuple[torch.Tensor, dict[str, float]]:
    """`cmax_loss` (focus over `warps`) of the last refinement of `net(batch)` (design choice: the loss
    costs more than the network on CPU; the GRU state still carries the gradient to every refinement)."""
    out = net(batch, all_outputs=False)[-1]
    return cmax_loss(out, [events], warps=warps)
