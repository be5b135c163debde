"""Classical baseline: the best single global translation per window by contrast maximisation.

Coarse-to-fine grid search of the velocity `v` (px per window) maximising the variance of the
blurred IWE of `x_e - tau_e v` (Gallego et al. 2018, "A Unifying Contrast Maximization Framework"):
a coarse grid on an image downsampled so its longer side is about `COARSE_SIDE_PX`, searched over
+-`MAX_SHIFT_FRACTION` of the sensor, then 3 x 3 grids of halving steps down to `FINE_STEP_PX`.
A grid search cannot be trapped by the local optima of gradient ascent on a sharp IWE.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from emotive_core.unsupervised.fwl import BLUR_SIGMA_PX
from emotive_core.unsupervised.iwe import gaussian_blur, image_of_warped_events

#: longer side (px) of the coarse search image; search range +- this fraction of the sensor per window
COARSE_SIDE_PX = 32
MAX_SHIFT_FRACTION = 0.5
#: last refinement step, px per window
FINE_STEP_PX = 0.25
#: at most this many events (evenly spaced in time order) take part in the coarse / the fine search
MAX_COARSE_EVENTS = 5_000
MAX_SEARCH_EVENTS = 50_000
#: events x candidates splatted at once (memory bound)
CHUNK_SPLATS = 2_000_000


def _contrast(xy: Tensor, tau: Tensor, v: Tensor, size: tuple[int, int], scale: float) -> Tensor:
    """Variance of the blurred IWE (sensor scaled by `scale`) for each candidate `v [K, 2]`: `[K]`.

    Splats on the bounding box of the warped events (plus the blur's reach) and normalises by the
    whole image's pixel count, which equals the full-image variance when no event leaves the sensor.
    """
    npix = max(1, math.ceil(size[0] * scale)) * max(1, math.ceil(size[1] * scale))
    chunk = max(1, CHUNK_SPLATS // max(1, xy.shape[0]))
    margin = 2 + math.ceil(3 * BLUR_SIGMA_PX)
    out = []
    for k in range(0, v.shape[0], chunk):
        vk = v[k : k + chunk]
        warped = (xy.unsqueeze(0) - tau.view(1, -1, 1) * vk.unsqueeze(1)) * scale  # [K, N, 2]
        lo = torch.floor(warped.reshape(-1, 2).min(0).values) - margin
        hi = torch.ceil(warped.reshape(-1, 2).max(0).values) + margin
        img = image_of_warped_events(warped - lo, (int(hi[1] - lo[1]) + 1, int(hi[0] - lo[0]) + 1))
        img = gaussian_blur(img, BLUR_SIGMA_PX).flatten(1)
        mean = img.sum(1) / npix
        out.append((img * img).sum(1) / npix - mean * mean)
    return torch.cat(out)


def _subsample(xy: Tensor, tau: Tensor, n: int) -> tuple[Tensor, Tensor]:
    if xy.shape[0] <= n:
        return xy, tau
    keep = torch.linspace(0, xy.shape[0] - 1, n).round().long()
    return xy[keep], tau[keep]


def _grid(centre: Tensor, half: int, step: float) -> Tensor:
    a = torch.arange(-half, half + 1, dtype=centre.dtype) * step
    gx, gy = torch.meshgrid(a, a, indexing="xy")
    return centre + torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=1)


def global_translation(xy: Tensor, tau: Tensor, size: tuple[int, int]) -> Tensor:
    """The velocity `[2]` (x, y px per window) whose warp `x_e - tau_e v` maximises the contrast of
    the events `xy [N, 2]` at window times `tau [N]`; zero for fewer than 2 events."""
    xy, tau = xy.detach().float(), tau.detach().float()
    if xy.shape[0] < 2:
        return torch.zeros(2, dtype=torch.float32)
    xy, tau = _subsample(xy, tau, MAX_SEARCH_EVENTS)
    side = max(size)
    scale = min(1.0, COARSE_SIDE_PX / side)
    step = 1.0 / scale  # one coarse pixel, in sensor px
    half = max(1, round(MAX_SHIFT_FRACTION * side / step))
    best = torch.zeros(2, dtype=torch.float32)
    cand = _grid(best, half, step)
    best = cand[int(torch.argmax(_contrast(*_subsample(xy, tau, MAX_COARSE_EVENTS), cand, size, scale)))]
    step /= 2.0
    while step >= FINE_STEP_PX - 1e-9:
        cand = _grid(best, 1, step)
        best = cand[int(torch.argmax(_contrast(xy, tau, cand, size, min(1.0, 2.0 / step))))]
        step /= 2.0
    # zero motion is a translation too: keep it when the search ended on a worse one
    both = torch.stack([best, torch.zeros_like(best)])
    return both[int(torch.argmax(_contrast(xy, tau, both, size, 1.0)))].float()


def translation_flow(v: Tensor, size: tuple[int, int]) -> Tensor:
    """The constant flow field `[2, H, W]` of a translation `v [2]` px per window."""
    return v.float().view(2, 1, 1).expand(2, int(size[0]), int(size[1])).contiguous()
