"""Streaming inference: a stateful predictor for a stream of windows (`StreamingEmotive`).

Per window `[t0, t0 + dt)` after the first:
- feature reuse: the previous window `[t0 - dt, t0)` was the current window of an earlier call (back to
  back, or `dt / hop` calls ago with overlapping windows); its voxel and feature map are taken from a
  small cache, so the feature encoder runs once per window instead of twice and the previous voxel is
  not rebuilt. (The kymograph is an input of the current window only: nothing of it is recomputed.)
- warm start (E-RAFT's, for the whole curve): the previous call's refined free control points
  `P_2..P_Nc` (1/8 res) are forward-splatted to where each coarse pixel is at the new start,
  `x + T_prev(s)`, `s = (t0 - t0_prev) / dt` (the previous curve at the hop), and start the new
  refinement instead of `P = 0`; the new window's own knots and weights are kept (constant velocity:
  the motion over the next window is taken to be the motion over the last one). Holes of the splat
  take the nearest splatted value (E-RAFT fills them by nearest-neighbour interpolation too).
- a cold start (exactly `Emotive.predict`) on the first window and after a reset: a time jump
  backwards, a gap (`t0 - t0_prev > dt`: the windows neither touch nor overlap), another sensor
  size, window length or input scale, or `reset()`.
Iterations: as `Emotive.predict` (`iters=None`: the model's `cfg.iters`). docs/benchmarks.md
("Streaming") has the accuracy against iterations, cold and warm, from which the real-time profile's
count is chosen.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from emotive_core.model.config import ModelConfig
from emotive_core.model.emotive import CoarseState
from emotive_core.model.inference import (
    Emotive,
    Motion3D,
    _to_motion,
    window_request,
)
from emotive_core.model.inputs import collate
from emotive_core.model.onnx_backend import BackendUnavailableError, OnnxRefiner
from emotive_core.nurbs import Trajectory
from emotive_core.predictor import EventWindow, WindowPredictor, predict_made_up_windows

#: Warm start off by default: measured worse for the embedded default model (docs/benchmarks.md
#: "Streaming": EPE 2.13 warm vs 1.49 cold px); it was trained from P = 0 only, E-RAFT with warm starts.
WARM_DEFAULT = False


@dataclass
class StreamStats:
    """Counters since construction: windows run cold / warm, feature maps reused, resets by reason."""

    cold: int = 0
    warm: int = 0
    features_reused: int = 0
    resets: int = 0


def forward_splat(values: Tensor, disp: Tensor) -> Tensor:
    """Move per-pixel `values [B, C, H, W]` to `round(x + disp)` (`disp [B, 2, H, W]` px, x then y).

    Several sources on one target are averaged; targets outside the image are dropped; pixels no
    source lands on take the nearest landed value (all zero when nothing lands).
    """
    from scipy.ndimage import distance_transform_edt

    b, c, h, w = values.shape
    ys, xs = torch.meshgrid(
        torch.arange(h, device=values.device), torch.arange(w, device=values.device), indexing="ij"
    )
    out = torch.zeros_like(values)
    for i in range(b):
        tx = torch.round(xs + disp[i, 0]).long()
        ty = torch.round(ys + disp[i, 1]).long()
        ok = (tx >= 0) & (tx < w) & (ty >= 0) & (ty < h) & torch.isfinite(disp[i]).all(0)
        idx = (ty * w + tx)[ok]
        acc = torch.zeros(c, h * w, dtype=values.dtype, device=values.device)
        acc.index_add_(1, idx, values[i].reshape(c, -1)[:, ok.reshape(-1)])
        cnt = torch.zeros(h * w, dtype=values.dtype, device=values.device)
        cnt.index_add_(0, idx, torch.ones_like(idx, dtype=values.dtype))
        hit = cnt > 0
        if not bool(hit.any()):
            continue
        acc[:, hit] /= cnt[hit]
        near = distance_transform_edt(
            ~hit.reshape(h, w).cpu().numpy(), return_distances=False, return_indices=True
        )
        flat = torch.from_numpy(np.ascontiguousarray(near[0] * w + near[1]).reshape(-1)).to(values.device)
        out[i] = acc[:, flat].reshape(c, h, w)
    return out


def warm_start(state: CoarseState, s: float, degree: int) -> Tensor:
    """Initial free control points `[B, N_c - 1, 2, H8, W8]` for a window starting `s` windows after
    the one `state` holds: `state.free` forward-splatted by the previous curve's displacement `T(s)`
    (1/8-res px; `s <= 1` evaluates the curve, `s > 1` is not warm-started by `StreamingEmotive`)."""
    free = state.free
    b, nf, _, h8, w8 = free.shape
    ctrl = torch.cat([torch.zeros_like(free[:, :1]), free], dim=1).permute(0, 3, 4, 1, 2)  # [B,H8,W8,N,2]
    disp = Trajectory(ctrl, state.weights, state.knots, degree).at(float(s))  # [B, H8, W8, 2]
    moved = forward_splat(free.reshape(b, nf * 2, h8, w8), disp.permute(0, 3, 1, 2))
    return moved.reshape(free.shape)


class StreamingEmotive(WindowPredictor[Motion3D]):
    """`Emotive.predict` for consecutive (or overlapping) windows, with feature reuse and warm start.

    Same call as `Emotive.predict` (it fits `emotive_stream.pipeline.Predictor`); one instance per
    event stream, called in stream order from one thread.
    """

    def __init__(self, model: Emotive, warm: bool = WARM_DEFAULT, refiner: OnnxRefiner | None = None) -> None:
        """refiner: the network's last refinement run by another backend (`onnx_backend.OnnxRefiner`) instead
        of `model.net.refine` (torch); it has no warm start (BackendUnavailableError with `warm`)."""
        if warm and refiner is not None:
            raise BackendUnavailableError("warm start is torch-only (the graph starts at P = 0)")
        self.model = model
        self.warm = bool(warm)
        self.refiner = refiner
        self.stats = StreamStats()
        self._key: tuple | None = None
        self._cache: OrderedDict[int, tuple[Tensor, Tensor]] = OrderedDict()  # t0 -> (voxel, fmap)
        self._last: tuple[int, CoarseState | None] | None = None  # t0, and the state a warm start needs

    @property
    def cfg(self) -> ModelConfig:  # the same attribute as Emotive's
        return self.model.cfg

    @property
    def precision(self) -> str:
        return self.model.precision

    def reset(self) -> None:
        """Forget the stream: the next window starts cold."""
        if self._last is not None or self._cache:
            self.stats.resets += 1
        self._key, self._last = None, None
        self._cache.clear()

    def warm_up(
        self, sensor_size: tuple[int, int], window_us: int, iters: int | None = None, input_scale: float = 1.0
    ) -> bool:
        """`WindowPredictor.warm_up` (ONNX graph and first calls); the made-up windows are not counted
        in `stats`."""
        predict_made_up_windows(self, sensor_size, window_us, iters, input_scale)
        self.stats = StreamStats()
        return True

    def predict_window(
        self,
        window: EventWindow,
        sensor_size: tuple[int, int],
        iters: int | None = None,
        input_scale: float = 1.0,
    ) -> Motion3D:
        """3D motion of `window`, as `Emotive.predict_window` (arguments and outputs alike)."""
        req = window_request(window, sensor_size, input_scale)
        t0, dt, size = req.t0, req.dt, req.size
        key = (size, dt, req.scale)
        if key != self._key:
            self.reset()
            self._key = key
        if self._last is not None and not 0 < t0 - self._last[0] <= dt:
            self.reset()  # a jump backwards or a gap: start cold
            self._key = key
        cached = self._cache.get(t0 - dt)
        inputs = req.inputs(self.cfg, with_prev=cached is None)
        dev = self.model.device
        batch = {k: v.to(dev) for k, v in collate([inputs]).items()}
        fmap_prev = None
        if cached is not None:
            batch["voxel_prev"], fmap_prev = cached
            self.stats.features_reused += 1
        warm = self.warm and self._last is not None
        state: CoarseState | None = None
        with torch.inference_mode():
            if self.refiner is not None:
                out, fmap = self.refiner(batch, self.cfg.iters if iters is None else iters, fmap_prev)
            else:
                free0 = None
                if warm:
                    assert self._last is not None and self._last[1] is not None
                    free0 = warm_start(self._last[1], (t0 - self._last[0]) / dt, self.model.net.degree)
                outs, state = self.model.net.refine(
                    batch, iters, all_outputs=False, fmap_prev=fmap_prev, free_init=free0
                )
                out, fmap = outs[-1], state.fmap
            motion = _to_motion(out, t0, dt, req.sensor_size, req.scale)
        if warm:
            self.stats.warm += 1
        else:
            self.stats.cold += 1
        self._last = (t0, state)
        self._cache[t0] = (batch["voxel_curr"], fmap)
        for start in [s for s in self._cache if s < t0 - dt + 1]:
            del self._cache[start]  # only windows that can still be a later window's previous one
        return motion
