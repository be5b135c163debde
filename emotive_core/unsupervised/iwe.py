"""Image of warped events (IWE) by bilinear splatting, and its Gaussian blur (torch, differentiable)."""

from __future__ import annotations

import math
from typing import cast

import torch
import torch.nn.functional as F
from torch import Tensor

from emotive_core.errors import EmotiveError


class IWEError(EmotiveError):
    """Bad IWE input: coordinates not `[N, 2]`, a bad image size or blur sigma."""


def image_of_warped_events(xy: Tensor, size: tuple[int, int], weights: Tensor | None = None) -> Tensor:
    """Bilinear splatting of events at float positions `xy [..., N, 2]` (x, y px) into `[..., H, W]`.

    Each event adds `weights [..., N]` (default 1) to its four neighbouring pixels in proportion to
    the bilinear kernel; contributions outside the image are dropped. Differentiable w.r.t. `xy`.
    Leading dims are independent images (e.g. candidate warps).
    """
    if xy.dim() < 2 or xy.shape[-1] != 2:
        raise IWEError(f"xy must be [..., N, 2] (x, y) px, got {tuple(xy.shape)}")
    h, w = int(size[0]), int(size[1])
    if h < 1 or w < 1:
        raise IWEError(f"size must be (H, W) >= 1, got {size}")
    lead = xy.shape[:-2]
    nb = int(torch.tensor(lead).prod()) if lead else 1
    flat = xy.reshape(nb, -1, 2)
    img = torch.zeros(nb * h * w, dtype=xy.dtype, device=xy.device)
    if flat.shape[1] > 0:
        x, y = flat[..., 0], flat[..., 1]
        x0, y0 = torch.floor(x.detach()), torch.floor(y.detach())
        fx, fy = x - x0, y - y0
        x0, y0 = x0.long(), y0.long()
        base = (torch.arange(nb, device=xy.device) * (h * w)).unsqueeze(-1)
        wt = torch.ones_like(x) if weights is None else weights.to(xy.dtype).reshape(nb, -1).expand_as(x)
        for dx, dy, k in (
            (0, 0, (1 - fx) * (1 - fy)),
            (1, 0, fx * (1 - fy)),
            (0, 1, (1 - fx) * fy),
            (1, 1, fx * fy),
        ):
            xi, yi = x0 + dx, y0 + dy
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            img = img.index_add(0, (base + yi * w + xi)[ok], (k * wt)[ok])
    return img.reshape(*lead, h, w)


def gaussian_blur(img: Tensor, sigma: float) -> Tensor:
    """`img [..., H, W]` convolved with a normalised Gaussian of `sigma` px (radius ceil(3 sigma), zero
    padding); `sigma = 0` returns `img`."""
    if sigma < 0 or not math.isfinite(sigma):
        raise IWEError(f"sigma must be a finite number >= 0 px, got {sigma}")
    if sigma == 0:
        return img
    r = max(1, math.ceil(3 * sigma))
    a = torch.arange(-r, r + 1, dtype=img.dtype, device=img.device)
    g = torch.exp(-0.5 * (a / sigma) ** 2)
    g = g / g.sum()
    h, w = img.shape[-2:]
    # separable, as weighted sums of shifted copies: far faster on CPU than a 1-channel conv2d
    x = F.pad(img, (r, r))
    # sums of 2 r + 1 >= 3 tensors: Tensors (sum's start 0 makes mypy add a Literal[0])
    x = cast(Tensor, sum(g[i] * x[..., i : i + w] for i in range(2 * r + 1)))
    x = F.pad(x, (0, 0, r, r))
    return cast(Tensor, sum(g[i] * x[..., i : i + h, :] for i in range(2 * r + 1)))
