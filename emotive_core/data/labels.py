"""Label masks shared by the synthetic scene families (driving, layered).

Paper (supp., motion in depth): labels near object boundaries are masked. We mask `boundary_px`
around every change of surface and points hidden by another surface at t0 + dt where they land
inside the image.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def surface_edges(sid_map: np.ndarray, boundary_px: int) -> np.ndarray:
    """bool [H, W]: pixels within `boundary_px` (>= 1) of a change of surface id in `sid_map` [H, W]."""
    edge = np.zeros(sid_map.shape, dtype=bool)
    dx = sid_map[:, 1:] != sid_map[:, :-1]
    dy = sid_map[1:, :] != sid_map[:-1, :]
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    edge[1:, :] |= dy
    edge[:-1, :] |= dy
    if boundary_px > 1:
        edge = ndimage.binary_dilation(edge, np.ones((3, 3), bool), iterations=boundary_px - 1)
    return edge


def occluded_at_end(
    sid_map: np.ndarray, sid_end: np.ndarray, flow: np.ndarray, valid: np.ndarray
) -> np.ndarray:
    """bool [H, W]: valid pixels whose flow [2, H, W] (px) lands, rounded, inside the image on a
    pixel that shows another surface at the window end (`sid_end` [H, W])."""
    h, w = sid_map.shape
    xt = np.rint(np.arange(w)[None, :] + flow[0]).astype(np.int64)
    yt = np.rint(np.arange(h)[:, None] + flow[1]).astype(np.int64)
    inside = valid & (xt >= 0) & (xt < w) & (yt >= 0) & (yt < h)
    occluded = np.zeros((h, w), dtype=bool)
    occluded[inside] = sid_end[yt[inside], xt[inside]] != sid_map[inside]
    return occluded
