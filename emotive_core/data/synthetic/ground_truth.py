"""The labels of one window from a scene's geometry, shared by both scene families.

A scene gives, for the window [t0, t0 + window): the surface seen at each pixel at t0 and at
t0 + window, its camera depth at t0, its instance, and `flow_at(tau)`: where the surface point
seen at a pixel at t0 is at t0 + tau * window. Names, shapes and units of the labels: `Sample`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from emotive_core.data.labels import occluded_at_end, surface_edges
from emotive_core.data.sample import WindowLabels
from emotive_core.data.synthetic.config import SceneConfig

#: tau -> (flow float32 [2, H, W] px, where it is defined bool [H, W], camera z [N] m at t0 + tau window)
FlowAt = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def inside_frame(flow: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """`valid` [H, W] restricted to pixels whose flow [2, H, W] (px) lands inside the image."""
    h, w = valid.shape
    xs = np.arange(w, dtype=np.float32)[None, :] + flow[0]
    ys = np.arange(h, dtype=np.float32)[:, None] + flow[1]
    return valid & (xs >= 0) & (xs <= w - 1) & (ys >= 0) & (ys <= h - 1)


def window_labels(
    config: SceneConfig,
    flow_at: FlowAt,
    depth: np.ndarray,
    sid: np.ndarray,
    sid_end: np.ndarray,
    instance: np.ndarray,
) -> WindowLabels:
    """Labels `flow`, `flow_valid`, `flow_at` (config.taus), `mid`, `mid_valid`, `depth`, `instance`.

    depth [N]: camera z (m) at t0 of the point seen at each pixel; sid, sid_end int [N]: the surface
    seen at t0 and at t0 + window (-1 = none); instance [N]: the instance of that surface. M = Z1 / Z0;
    `mid_valid` leaves out surface boundaries (`config.boundary_px`) and points hidden at the end.
    """
    h, w = config.height, config.width
    hit = sid >= 0
    flow, valid, z1 = flow_at(1.0)
    flow_at_taus = {float(tau): flow_at(tau)[:2] for tau in config.taus}
    with np.errstate(divide="ignore", invalid="ignore"):
        mid = np.where(valid.ravel(), z1 / depth, 1.0).astype(np.float32).reshape(h, w)
    sid_map = sid.reshape(h, w)
    edge = surface_edges(sid_map, config.boundary_px)  # the paper's boundary masking
    occluded = occluded_at_end(sid_map, sid_end.reshape(h, w), flow, valid)
    if config.flow_in_frame_only:
        valid = inside_frame(flow, valid)
    mid_valid = valid & ~edge & ~occluded & np.isfinite(mid) & (mid > 0)
    return {
        "flow": flow,
        "flow_valid": valid,
        "flow_at": flow_at_taus,
        "mid": mid,
        "mid_valid": mid_valid,
        "depth": np.where(hit, depth, 0.0).astype(np.float32).reshape(h, w),
        "instance": np.where(hit, instance, 0).astype(np.int32).reshape(h, w),
    }
