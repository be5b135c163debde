"""RAFT convex x8 upsampling (3x3 neighbourhood, softmax mask) and nearest upsampling of knots/weights."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def convex_upsample(x: Tensor, mask: Tensor, factor: int = 8, scale: float | None = None) -> Tensor:
    """`x [B, C, H, W]`, `mask [B, 9 * f^2, H, W]` -> `[B, C, f*H, f*W]`.

    Each fine pixel is a convex combination of the 3x3 coarse neighbours (zero padded, as RAFT).
    `scale` multiplies the values (default `factor`: displacements in coarse px become fine px).
    """
    b, c, h, w = x.shape
    m = torch.softmax(mask.view(b, 9, factor * factor, h, w), dim=1)  # RAFT's [9, f, f] mask layout
    s = float(factor) if scale is None else scale
    up = F.unfold(s * x, (3, 3), padding=1).view(b, c, 9, 1, h, w)
    # accumulate the 9 neighbours (3.6x faster on CPU than RAFT's broadcast [B, C, 9, f, f, H, W] + sum)
    out = m[:, None, 0] * up[:, :, 0]  # [B, C, f*f, H, W]
    for k in range(1, 9):
        out = out.addcmul_(m[:, None, k], up[:, :, k])
    out = out.view(b, c, factor, factor, h, w).permute(0, 1, 4, 2, 5, 3)
    return out.reshape(b, c, factor * h, factor * w)


def nearest_upsample(x: Tensor, factor: int = 8) -> Tensor:
    """`[B, C, H, W]` -> `[B, C, f*H, f*W]` by repetition (knots and weights are not displacements)."""
    b, c, h, w = x.shape
    return x[:, :, :, None, :, None].expand(b, c, h, factor, w, factor).reshape(b, c, h * factor, w * factor)
