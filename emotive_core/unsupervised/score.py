"""Label-free scores of a model on recordings: per window and per recording flow-warp loss (plain and
blurred) for the model's linear and trajectory warps, zero flow and the global-translation baseline.

Windows are `WINDOW_US` (100 ms) long; the model sees the window and the one before it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from emotive_core.model.inference import Emotive, Motion3D
from emotive_core.model.weights import longer_side_input_scale
from emotive_core.unsupervised.baseline import global_translation, translation_flow
from emotive_core.unsupervised.fwl import FlowWarpLoss, ReferenceImage
from emotive_core.unsupervised.warp import (
    event_coordinates,
    event_trajectories,
    warp_by_flow,
    warp_by_trajectory,
)
from emotive_core.unsupervised.windows import WINDOW_US, window_events

#: scored warps, in report order
METHODS = ("model_trajectory", "model_linear", "zero", "global_translation")
@dataclass
class WindowScore:
    """One window's scores: `fwl[method]` for each of `METHODS` present; the baseline's velocity
    (px per window); the model's median |ln M| over event pixels; images for the pictures."""

    t0_us: int
    events: int
    fwl: dict[str, FlowWarpLoss]
    baseline_velocity: tuple[float, float] | None = None
    median_abs_log_mid: float | None = None
    images: dict[str, np.ndarray] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        """Flat JSON-able dict: `t0_us`, `events`, `<method>_plain`, `<method>_blurred`, ..."""
        out: dict[str, Any] = {"t0_us": self.t0_us, "events": self.events}
        for m, f in self.fwl.items():
            out[f"{m}_plain"], out[f"{m}_blurred"] = f.plain, f.blurred
        if self.baseline_velocity is not None:
            out["baseline_vx"], out["baseline_vy"] = self.baseline_velocity
        if self.median_abs_log_mid is not None:
            out["median_abs_log_mid"] = self.median_abs_log_mid
        return out


def model_warps(motion: Motion3D, xy: torch.Tensor, tau: torch.Tensor) -> dict[str, torch.Tensor]:
    """Events warped to the window start by the model's flow at tau = 1 and by its trajectory."""
    traj = event_trajectories(
        torch.from_numpy(motion.control_points),
        torch.from_numpy(motion.weights),
        torch.from_numpy(motion.knots),
        motion.degree,
        xy,
    )
    with torch.inference_mode():
        return {
            "model_linear": warp_by_flow(xy, tau, torch.from_numpy(motion.flow)),
            "model_trajectory": warp_by_trajectory(xy, tau, traj, 0.0),
        }


def score_window(
    model: Emotive | None,
    events: np.ndarray,
    size: tuple[int, int],
    t0: int,
    window_us: int = WINDOW_US,
    input_scale: float | None = None,
    baseline: bool = True,
    keep_images: bool = False,
) -> WindowScore:
    """Scores of the window `[t0, t0 + window_us)` of sorted `events` on an `(H, W)` sensor."""
    prev, curr = window_events(events, t0, window_us)
    xy, tau = event_coordinates(curr, t0, window_us)
    ref = ReferenceImage(xy, size)
    warped: dict[str, torch.Tensor] = {"zero": xy}
    velocity = mid_stat = None
    if model is not None:
        scale = longer_side_input_scale(size) if input_scale is None else float(input_scale)
        motion = model.predict(prev, curr, size, t_start_us=t0, window_us=window_us, input_scale=scale)
        warped.update(model_warps(motion, xy, tau))
        if len(curr):
            m = motion.motion_in_depth[curr["y"].astype(np.intp), curr["x"].astype(np.intp)]
            mid_stat = float(np.median(np.abs(np.log(np.maximum(m, 1e-6)))))
    if baseline:
        v = global_translation(xy, tau, size)
        velocity = (float(v[0]), float(v[1]))
        warped["global_translation"] = warp_by_flow(xy, tau, translation_flow(v, size))
    fwl = {m: ref.fwl(warped[m]) for m in METHODS if m in warped}
    images = {}
    if keep_images:
        from emotive_core.unsupervised.iwe import image_of_warped_events

        images = {m: image_of_warped_events(warped[m], size).numpy() for m in warped}
    return WindowScore(int(t0), int(len(curr)), fwl, velocity, mid_stat, images)


def summarise(windows: Sequence[WindowScore]) -> dict[str, float]:
    """Per-recording medians over windows: `<method>_plain`, `<method>_blurred` (NaN-free windows)."""
    rows = [w.row() for w in windows]
    keys = sorted(
        {k for r in rows for k in r if k.endswith(("_plain", "_blurred")) or k == "median_abs_log_mid"}
    )
    out: dict[str, float] = {"windows": float(len(rows))}
    for k in keys:
        vals = [r[k] for r in rows if k in r and r[k] is not None and math.isfinite(r[k])]
        out[k] = float(np.median(vals)) if vals else math.nan
    return out
