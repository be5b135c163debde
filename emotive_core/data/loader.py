"""torch glue between datasets of `Sample` and the network: augmentation (random crop, flips),
`Sample` -> model inputs + ground-truth tensors, collate, a resumable (distributed) sampler and
worker seeding.

Augmentation works on the events and the label maps *before* the representations are built
(a kymograph sums over a whole axis, so it cannot be cropped afterwards). Randomness per item is
drawn from `numpy.random.default_rng([seed, epoch, index])`, so an item is the same whatever the
worker, the process count or a resume.
"""

from __future__ import annotations

import dataclasses
import random
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
import torch
from torch.utils.data import Dataset, DistributedSampler

from emotive_core.data.sample import Sample
from emotive_core.errors import EmotiveError
from emotive_core.model.config import ModelConfig

__all__ = [
    "LoaderError",
    "AugmentConfig",
    "crop_sample",
    "flip_sample",
    "pan_events",
    "pan_sample",
    "augment_sample",
    "targets_from_sample",
    "inputs_from_sample",
    "SampleDataset",
    "collate_items",
    "ResumableSampler",
    "seed_worker",
    "seed_everything",
    "TARGET_KEYS",
]

#: offset draws per crop when `AugmentConfig.crop_min_events` is set (choice: bounds the cost)
CROP_TRIES = 8

#: keys of the ground-truth part of a collated batch (everything else goes to the network).
TARGET_KEYS = ("flow", "flow_valid", "mid", "mid_valid", "flow_at", "flow_at_valid", "flow_at_tau")


class LoaderError(EmotiveError):
    """Bad augmentation settings, or samples that cannot go into one batch."""


@dataclass
class AugmentConfig:
    """Training augmentation. `crop`: (height, width) of a random crop in pixels, or None (crops of
    larger frames keep the sensor's pixel scale: speeds in px and events per pixel of the real
    size); `crop_min_events`: redraw the crop offset (up to CROP_TRIES draws, keeping the one with
    the most events) until the crop holds at least this many events of the current window (0 = any
    crop); `hflip` / `vflip`: probability of a left-right / up-down flip; `pan`: the largest image
    velocity (px per window, each axis) of a random global pan added to every sample (`pan_sample`;
    0 = none): with it, where a pixel is no longer tells how it moves, so the flow must be read from
    the events (the first defaults learnt a scene prior and ignored a 15 px pan of real events);
    `pan_probability`: the share of samples that get a pan (1 = every one); `pan_drops_mid`: mark a
    panned sample's motion-in-depth label invalid (Algorithm 1 reads M from the trajectory's speed
    ratio, which a pan changes, while `pan_sample` keeps the label; docs/design-choices.md)."""

    crop: tuple[int, int] | None = None
    crop_min_events: int = 0
    hflip: float = 0.0
    vflip: float = 0.0
    pan: float = 0.0
    pan_probability: float = 1.0
    pan_drops_mid: bool = False

    def __post_init__(self) -> None:
        if self.crop is not None:
            c = tuple(int(v) for v in self.crop)
            if len(c) != 2 or min(c) < 8:
                raise LoaderError(f"augment.crop must be (height, width) >= 8 px, got {self.crop}")
            self.crop = (c[0], c[1])
        if int(self.crop_min_events) < 0:
            raise LoaderError(f"augment.crop_min_events must be >= 0, got {self.crop_min_events}")
        self.crop_min_events = int(self.crop_min_events)
        for name in ("hflip", "vflip", "pan_probability"):
            p = float(getattr(self, name))
            if not 0.0 <= p <= 1.0:
                raise LoaderError(f"augment.{name} is a probability in [0, 1], got {p}")
            setattr(self, name, p)
        self.pan = float(self.pan)
        if not (np.isfinite(self.pan) and self.pan >= 0.0):
            raise LoaderError(f"augment.pan must be a finite speed >= 0 px per window, got {self.pan}")
        if not isinstance(self.pan_drops_mid, bool):
            raise LoaderError(f"augment.pan_drops_mid must be true or false, got {self.pan_drops_mid!r}")

    @property
    def active(self) -> bool:
        """Whether any augmentation is on."""
        return self.crop is not None or self.hflip > 0 or self.vflip > 0 or self.pan > 0

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> AugmentConfig:
        """From a config mapping (keys as the fields); unknown keys raise LoaderError."""
        data = dict(data or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise LoaderError(f"unknown augment keys {unknown}; known: {sorted(known)}")
        return cls(**data)


def _crop_events(
    ev: np.ndarray, xy: np.ndarray | None, y0: int, x0: int, h: int, w: int
) -> tuple[np.ndarray, np.ndarray | None]:
    if xy is None:
        keep = (ev["x"] >= x0) & (ev["x"] < x0 + w) & (ev["y"] >= y0) & (ev["y"] < y0 + h)
        out = ev[keep].copy()
        out["x"] -= x0
        out["y"] -= y0
        return out, None
    # sub-pixel (rectified) coordinates: keep what lands inside the crop; the integer fields
    # follow the rectified position so that they stay on the cropped sensor.
    shifted = xy - np.array([x0, y0], dtype=xy.dtype)
    keep = (
        (shifted[:, 0] > -0.5)
        & (shifted[:, 0] < w - 0.5)
        & (shifted[:, 1] > -0.5)
        & (shifted[:, 1] < h - 0.5)
    )
    out = ev[keep].copy()
    sxy = shifted[keep]
    out["x"] = np.clip(np.rint(sxy[:, 0]), 0, w - 1).astype(out["x"].dtype)
    out["y"] = np.clip(np.rint(sxy[:, 1]), 0, h - 1).astype(out["y"].dtype)
    return out, np.ascontiguousarray(sxy, dtype=xy.dtype)


def crop_sample(sample: Sample, y0: int, x0: int, height: int, width: int) -> Sample:
    """The sub-window `[y0, y0 + height) x [x0, x0 + width)` (pixels) of a sample: events shifted,
    label maps cut, principal point shifted. Raises LoaderError if it leaves the sensor."""
    H, W = (int(v) for v in sample.sensor_size)
    if not (0 <= y0 and 0 <= x0 and height >= 1 and width >= 1 and y0 + height <= H and x0 + width <= W):
        raise LoaderError(
            f"crop rows [{y0}, {y0 + height}) x cols [{x0}, {x0 + width}) leaves the sensor "
            f"(H, W) = ({H}, {W})"
        )
    rows, cols = slice(y0, y0 + height), slice(x0, x0 + width)

    @overload
    def cut(a: np.ndarray) -> np.ndarray: ...
    @overload
    def cut(a: None) -> None: ...
    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.ascontiguousarray(a[..., rows, cols])

    ev_p, xy_p = _crop_events(sample.events_prev, sample.xy_prev, y0, x0, height, width)
    ev_c, xy_c = _crop_events(sample.events_curr, sample.xy_curr, y0, x0, height, width)
    K = None
    if sample.K is not None:
        K = sample.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
    return dataclasses.replace(
        sample,
        events_prev=ev_p,
        events_curr=ev_c,
        xy_prev=xy_p,
        xy_curr=xy_c,
        sensor_size=(height, width),
        flow=cut(sample.flow),
        flow_valid=cut(sample.flow_valid),
        flow_at={tau: (cut(f), cut(v)) for tau, (f, v) in sample.flow_at.items()},
        mid=cut(sample.mid),
        mid_valid=cut(sample.mid_valid),
        depth=cut(sample.depth),
        instance=cut(sample.instance),
        K=K,
    )


def flip_sample(sample: Sample, horizontal: bool) -> Sample:
    """Mirror a sample left-right (`horizontal`) or up-down. Pixel `x -> W - 1 - x` (or `y`);
    the flow component along the flipped axis changes sign; `M` and depth are unchanged in value
    (a mirrored world); the principal point mirrors (`c -> W - 1 - c`)."""
    H, W = (int(v) for v in sample.sensor_size)
    axis, field_, size = (-1, "x", W) if horizontal else (-2, "y", H)
    comp = 0 if horizontal else 1

    @overload
    def mirror(a: np.ndarray) -> np.ndarray: ...
    @overload
    def mirror(a: None) -> None: ...
    def mirror(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.ascontiguousarray(np.flip(a, axis=axis))

    def mirror_flow(f: np.ndarray) -> np.ndarray:
        out = np.ascontiguousarray(np.flip(f, axis=-1 if horizontal else -2))
        out[comp] = -out[comp]
        return out

    def mirror_events(ev: np.ndarray, xy: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        out = ev.copy()
        out[field_] = (size - 1 - ev[field_].astype(np.int64)).astype(ev[field_].dtype)
        if xy is None:
            return out, None
        xy2 = xy.copy()
        xy2[:, comp] = (size - 1) - xy2[:, comp]
        return out, xy2

    ev_p, xy_p = mirror_events(sample.events_prev, sample.xy_prev)
    ev_c, xy_c = mirror_events(sample.events_curr, sample.xy_curr)
    K = None
    if sample.K is not None:
        K = sample.K.copy()
        K[comp, 2] = (size - 1) - K[comp, 2]
    return dataclasses.replace(
        sample,
        events_prev=ev_p,
        events_curr=ev_c,
        xy_prev=xy_p,
        xy_curr=xy_c,
        flow=mirror_flow(sample.flow),
        flow_valid=mirror(sample.flow_valid),
        flow_at={tau: (mirror_flow(f), mirror(v)) for tau, (f, v) in sample.flow_at.items()},
        mid=mirror(sample.mid),
        mid_valid=mirror(sample.mid_valid),
        depth=mirror(sample.depth),
        instance=mirror(sample.instance),
        K=K,
    )


def pan_events(
    events: np.ndarray,
    t0_us: int,
    window_us: int,
    velocity: tuple[float, float],
    sensor_size: tuple[int, int],
    xy: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Events moved by a global pan `velocity` (vx, vy) px per window: each by `v * tau`,
    `tau = (t - t0) / window_us` (negative before t0), to the nearest pixel; rectified sub-pixel
    coordinates `xy [N, 2]` move exactly (the integer fields follow them). Events pushed off the
    `(H, W)` sensor are dropped. Returns the events and their moved `xy` (None without one)."""
    if int(window_us) <= 0:
        raise LoaderError(f"pan: window_us={window_us}; expected > 0 us")
    H, W = (int(v) for v in sensor_size)
    tau = (events["t"].astype(np.float64) - int(t0_us)) / int(window_us)
    start = np.stack([events["x"], events["y"]], axis=1) if xy is None else xy
    pos = start.astype(np.float64) + tau[:, None] * np.asarray(velocity, dtype=np.float64)
    px = np.rint(pos)
    keep = (px[:, 0] >= 0) & (px[:, 0] < W) & (px[:, 1] >= 0) & (px[:, 1] < H)
    out = events[keep].copy()
    out["x"] = px[keep, 0].astype(out["x"].dtype)
    out["y"] = px[keep, 1].astype(out["y"].dtype)
    return out, None if xy is None else np.ascontiguousarray(pos[keep], dtype=xy.dtype)


def pan_sample(sample: Sample, vx: float, vy: float) -> Sample:
    """Add a global image pan of `(vx, vy)` px per window to a sample (`pan_events` on both windows).
    Labels follow exactly: flow `+ v`, flow at tau `+ v * tau`; pixels at t0 do not move, so the label
    maps' positions, validity, M and depth are unchanged (an image translation does not change depth;
    a small camera rotation makes one). The M that Algorithm 1 reads from the panned curve does
    change (docs/design-choices.md, "Training")."""
    t0, dt, size = int(sample.t_start_us), int(sample.window_us), sample.sensor_size

    def add(f: np.ndarray, tau: float) -> np.ndarray:
        out = np.array(f, dtype=np.float32, copy=True)
        out[0] += np.float32(vx * tau)
        out[1] += np.float32(vy * tau)
        return out

    ev_p, xy_p = pan_events(sample.events_prev, t0, dt, (vx, vy), size, sample.xy_prev)
    ev_c, xy_c = pan_events(sample.events_curr, t0, dt, (vx, vy), size, sample.xy_curr)
    return dataclasses.replace(
        sample,
        events_prev=ev_p,
        events_curr=ev_c,
        xy_prev=xy_p,
        xy_curr=xy_c,
        flow=add(sample.flow, 1.0),
        flow_at={tau: (add(f, float(tau)), v) for tau, (f, v) in sample.flow_at.items()},
    )


def augment_sample(sample: Sample, aug: AugmentConfig, rng: np.random.Generator) -> Sample:
    """Random global pan (on the whole frame, so that a crop sees events come in from outside it),
    then a random crop (uniform offset), then random flips, drawn from `rng`."""
    # a draw only when some samples stay unpanned, so that `pan_probability: 1` keeps the old stream
    if aug.pan > 0 and (aug.pan_probability >= 1.0 or rng.random() < aug.pan_probability):
        vx, vy = rng.uniform(-aug.pan, aug.pan, size=2)
        sample = pan_sample(sample, float(vx), float(vy))
        if aug.pan_drops_mid and sample.mid_valid is not None:
            sample = dataclasses.replace(sample, mid_valid=np.zeros_like(sample.mid_valid))
    if aug.crop is not None:
        H, W = (int(v) for v in sample.sensor_size)
        ch, cw = aug.crop
        if ch > H or cw > W:
            raise LoaderError(f"augment.crop {aug.crop} is larger than the sensor (H, W) = ({H}, {W})")
        y0 = int(rng.integers(0, H - ch + 1))
        x0 = int(rng.integers(0, W - cw + 1))
        if aug.crop_min_events > 0:
            ev = sample.events_curr
            best, best_n = (y0, x0), -1
            for _ in range(CROP_TRIES):
                n = int(
                    np.count_nonzero(
                        (ev["y"] >= y0) & (ev["y"] < y0 + ch) & (ev["x"] >= x0) & (ev["x"] < x0 + cw)
                    )
                )
                if n > best_n:
                    best, best_n = (y0, x0), n
                if n >= aug.crop_min_events:
                    break
                y0 = int(rng.integers(0, H - ch + 1))
                x0 = int(rng.integers(0, W - cw + 1))
            y0, x0 = best
        sample = crop_sample(sample, y0, x0, ch, cw)
    if aug.hflip > 0 and rng.random() < aug.hflip:
        sample = flip_sample(sample, horizontal=True)
    if aug.vflip > 0 and rng.random() < aug.vflip:
        sample = flip_sample(sample, horizontal=False)
    return sample


def targets_from_sample(sample: Sample) -> dict[str, torch.Tensor]:
    """Ground-truth tensors of one sample (no batch dim): `flow [2, H, W]` px, `flow_valid [H, W]`
    bool, `mid [H, W]` (1 where unknown), `mid_valid [H, W]` bool (all False where unknown),
    `flow_at [J, 2, H, W]`, `flow_at_valid [J, H, W]`, `flow_at_tau [J]` (J = 0 without
    intermediate ground truth)."""
    h, w = (int(v) for v in sample.sensor_size)
    flow = torch.from_numpy(np.ascontiguousarray(sample.flow, dtype=np.float32))
    valid = torch.from_numpy(np.ascontiguousarray(sample.flow_valid, dtype=bool))
    valid = valid & torch.isfinite(flow).all(0)
    flow = torch.nan_to_num(flow, nan=0.0, posinf=0.0, neginf=0.0)
    if sample.mid is not None and sample.mid_valid is not None:
        mid = torch.from_numpy(np.ascontiguousarray(sample.mid, dtype=np.float32))
        mid_valid = torch.from_numpy(np.ascontiguousarray(sample.mid_valid, dtype=bool))
        mid_valid = mid_valid & torch.isfinite(mid) & (mid > 0)
        mid = torch.where(mid_valid, mid, torch.ones_like(mid))
    else:
        mid = torch.ones(h, w)
        mid_valid = torch.zeros(h, w, dtype=torch.bool)
    taus = sorted(float(t) for t in sample.flow_at)
    if taus:
        fa = torch.stack(
            [torch.from_numpy(np.ascontiguousarray(sample.flow_at[t][0], dtype=np.float32)) for t in taus]
        )
        va = torch.stack(
            [torch.from_numpy(np.ascontiguousarray(sample.flow_at[t][1], dtype=bool)) for t in taus]
        )
        va = va & torch.isfinite(fa).all(1)
        fa = torch.nan_to_num(fa, nan=0.0, posinf=0.0, neginf=0.0)
    else:
        fa = torch.zeros(0, 2, h, w)
        va = torch.zeros(0, h, w, dtype=torch.bool)
    return {
        "flow": flow,
        "flow_valid": valid,
        "mid": mid,
        "mid_valid": mid_valid,
        "flow_at": fa,
        "flow_at_valid": va,
        "flow_at_tau": torch.tensor(taus, dtype=torch.float32),
    }


def _round_rectified(events: np.ndarray, xy: np.ndarray | None, sensor_size: tuple[int, int]) -> np.ndarray:
    """Events with x, y replaced by their rounded rectified coordinates (off-sensor ones dropped)."""
    if xy is None:
        return events
    h, w = sensor_size
    xr, yr = np.rint(xy[:, 0]), np.rint(xy[:, 1])
    keep = (xr >= 0) & (xr < w) & (yr >= 0) & (yr < h)
    out = events[keep].copy()
    out["x"] = xr[keep].astype(out["x"].dtype)
    out["y"] = yr[keep].astype(out["y"].dtype)
    return out


def inputs_from_sample(sample: Sample, cfg: ModelConfig) -> dict[str, torch.Tensor]:
    """Network inputs of one sample (no batch dim) via the model's `prepare_inputs` / `collate`."""
    from emotive_core.model.inputs import collate, prepare_inputs

    size = (int(sample.sensor_size[0]), int(sample.sensor_size[1]))
    # prepare_inputs takes integer pixels only: rectified sub-pixel events (DSEC) are rounded to the
    # nearest rectified pixel (choice; bilinear splatting would need xy support in prepare_inputs).
    ev_p = _round_rectified(sample.events_prev, sample.xy_prev, size)
    ev_c = _round_rectified(sample.events_curr, sample.xy_curr, size)
    inputs = prepare_inputs(ev_p, ev_c, size, int(sample.t_start_us), int(sample.window_us), cfg)
    return {k: v[0] for k, v in collate([inputs]).items()}


class SampleDataset(Dataset):
    """Wraps any indexable dataset of `Sample` (CarlaEvent3D, DSEC, a list): item `i` is a dict of
    network inputs (`voxel_prev`, ...) + targets (`TARGET_KEYS`) + `index` (int64 scalar).

    `augment` is applied with `rng = default_rng([seed, epoch, i])`; call `set_epoch` per epoch.
    """

    def __init__(
        self,
        samples: Sequence[Sample] | Any,
        cfg: ModelConfig,
        augment: AugmentConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.samples = samples
        self.cfg = cfg
        self.augment = augment or AugmentConfig()
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation draws of `epoch`."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.samples)

    def sample(self, index: int) -> Sample:
        """The (augmented) `Sample` behind item `index`."""
        s = self.samples[index]
        if self.augment.active:
            rng = np.random.default_rng([self.seed, self.epoch, int(index)])
            s = augment_sample(s, self.augment, rng)
        return s

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        s = self.sample(int(index))
        item = inputs_from_sample(s, self.cfg)
        item.update(targets_from_sample(s))
        item["index"] = torch.tensor(int(index), dtype=torch.int64)
        return item


def collate_items(items: Sequence[Mapping[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack per-item tensors into a batch (leading dim B). Raises LoaderError naming the key when
    shapes differ (e.g. sensor sizes without a crop, or different intermediate-time counts)."""
    if not items:
        raise LoaderError("cannot collate an empty list of items")
    keys = list(items[0])
    out: dict[str, torch.Tensor] = {}
    for key in keys:
        vals = [it[key] for it in items]
        shapes = {tuple(v.shape) for v in vals}
        if len(shapes) != 1:
            raise LoaderError(
                f"cannot batch '{key}': items have shapes {sorted(shapes)} (use a crop or batch size 1)"
            )
        out[key] = torch.stack(vals)
    if (
        "flow_at_tau" in out
        and out["flow_at_tau"].numel()
        and not torch.equal(out["flow_at_tau"], out["flow_at_tau"][:1].expand_as(out["flow_at_tau"]))
    ):
        raise LoaderError(
            f"items disagree on the intermediate ground-truth times: {out['flow_at_tau'].tolist()}"
        )
    return out


class ResumableSampler(DistributedSampler):
    """`DistributedSampler` (deterministic per `(seed, epoch)`, one shard per rank) that can start
    part-way through an epoch: `set_epoch(epoch, start=k)` skips this rank's first `k` indices,
    so a resumed run sees exactly the batches the uninterrupted run would have seen."""

    def __init__(
        self,
        dataset: Dataset,
        num_replicas: int = 1,
        rank: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = True,
    ) -> None:
        super().__init__(
            dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed, drop_last=drop_last
        )
        self.start = 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        """Select epoch `epoch`'s order; skip the first `start` indices of this rank's shard."""
        super().set_epoch(epoch)
        if start < 0 or start > self.num_samples:
            raise LoaderError(f"sampler start {start} outside [0, {self.num_samples}]")
        self.start = int(start)

    def __iter__(self) -> Iterator[int]:
        return iter(list(super().__iter__())[self.start :])

    def __len__(self) -> int:
        return self.num_samples - self.start


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (CPU and CUDA)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - third-party code may use the global RNG
    torch.manual_seed(seed)


def seed_worker(worker_id: int) -> None:
    """DataLoader `worker_init_fn`: derive numpy / python seeds from the worker's torch seed."""
    s = torch.initial_seed() % 2**32
    np.random.seed(s)  # noqa: NPY002 - third-party code may use the global RNG
    random.seed(s)
