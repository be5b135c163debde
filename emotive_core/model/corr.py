"""Spatial and temporal cost pyramids (paper eqs. 3-5) and their lookups.

Spatial: RAFT all-pairs correlation of `f_hw^p` and `f_hw^t` at 1/8 res, pyramid by 2D average
pooling, bilinear lookup of a `(2r+1)^2` window. Temporal: for sub-blocks `n = 2..N_a`, 1D all-pairs
correlation of sub-block 1 with sub-block `n` along each image axis, pyramid by 1D pooling; the
`(2r+1)^2` window of the 4D volume `C_ht (x) C_wt` is the outer product of two `(2r+1)` 1D samples,
so the 4D tensor is never built.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def window_offsets(radius: int, device: torch.device, dtype: torch.dtype) -> Tensor:
    """`[-r, ..., r]` as a `[2r+1]` tensor."""
    return torch.arange(-radius, radius + 1, device=device, dtype=dtype)


def avg_pool_2x2(x: Tensor) -> Tensor:
    """`F.avg_pool2d(x, 2, stride=2)` for `[N, C, H, W]` (odd trailing rows / columns dropped, as there) by
    strided sums: 1.5x faster on CPU for the `[HW, 1, H, W]` correlation volumes."""
    n, c, h, w = x.shape
    x = x[..., : h - h % 2, : w - w % 2]
    y = x[..., 0::2, :] + x[..., 1::2, :]
    return (y[..., 0::2] + y[..., 1::2]) * 0.25


class SpatialCorr:
    """All-pairs pyramid: `fmap1`, `fmap2` `[B, D, H, W]` -> lookups `[B, levels * (2r+1)^2, H, W]`."""

    def __init__(self, fmap1: Tensor, fmap2: Tensor, levels: int = 2, radius: int = 4) -> None:
        self.levels = levels
        self.radius = radius
        b, d, h, w = fmap1.shape
        # Paper eq. 3 divides by the feature dim D_s (RAFT divides by sqrt(D_s)); we follow the paper.
        # (the 1/D is applied to fmap1, D x HW values, rather than to the HW x HW volume)
        corr = torch.matmul((fmap1 / d).reshape(b, d, h * w).transpose(1, 2), fmap2.reshape(b, d, h * w))
        corr = corr.reshape(b * h * w, 1, h, w)
        self.pyramid = [corr]
        for _ in range(levels - 1):
            corr = avg_pool_2x2(corr)
            self.pyramid.append(corr)
        self.shape = (b, h, w)

    def __call__(self, coords: Tensor) -> Tensor:
        """`coords [B, 2, H, W]` absolute (x, y) positions in 1/8-res px -> costs `[B, L*(2r+1)^2, H, W]`."""
        b, h, w = self.shape
        r = self.radius
        off = window_offsets(r, coords.device, coords.dtype)
        dy, dx = torch.meshgrid(off, off, indexing="ij")
        delta = torch.stack([dx, dy], dim=-1).reshape(1, 2 * r + 1, 2 * r + 1, 2)  # (x, y), y-major
        centre = coords.permute(0, 2, 3, 1).reshape(b * h * w, 1, 1, 2)
        out = []
        for level, corr in enumerate(self.pyramid):
            hl, wl = corr.shape[-2:]
            pos = centre / 2**level + delta
            # normalise to [-1, 1] for grid_sample (align_corners=True: -1 and 1 are the outer centres)
            gx = 2 * pos[..., 0] / max(wl - 1, 1) - 1
            gy = 2 * pos[..., 1] / max(hl - 1, 1) - 1
            grid = torch.stack([gx, gy], dim=-1)
            s = F.grid_sample(corr, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
            out.append(s.reshape(b, h, w, -1))
        return torch.cat(out, dim=-1).permute(0, 3, 1, 2).contiguous()


def temporal_volumes(feat: Tensor, levels: int = 2) -> list[Tensor]:
    """`feat [B, N_a, D_t, L]` -> pyramid of `[B, N_a - 1, L, L / 2^l]` volumes for `n = 2..N_a`.

    `vol[b, n-2, i, j] = <feat[b, 0, :, i], pool(feat[b, n-1])[:, j]> / D_t` (paper eq. 4).
    """
    b, na, d, length = feat.shape
    ref = feat[:, :1].transpose(2, 3)  # [B, 1, L, D]
    vol = torch.matmul(ref, feat[:, 1:]) / d  # [B, N_a - 1, L, L]
    pyramid = [vol]
    for _ in range(levels - 1):
        k, s, t = vol.shape[1:]
        vol = F.avg_pool1d(vol.reshape(b * k * s, 1, t), 2, stride=2).reshape(b, k, s, t // 2)
        pyramid.append(vol)
    return pyramid


def sample_rows(vol: Tensor, vol_index: Tensor, src: Tensor, centre: Tensor, radius: int) -> Tensor:
    """Linear interpolation of `2r+1` unit-spaced taps around `centre` along the last axis of selected rows,
    zero outside.

    vol `[B, K, S, L]`; vol_index `[B, J, P]` (long, in `0..K-1`); src `[P]` (long, row in `0..S-1`);
    centre `[B, J, P]` (float position along L) -> `[B, J, 2r+1, P]` at `centre + (-r..r)`.
    The taps are integers apart, so all share one fractional weight: one gather of `2r+2` values.
    """
    b, k, s, length = vol.shape
    flat = vol.reshape(b, k * s * length)
    base = (vol_index * s + src.view(1, 1, -1)) * length  # [B, J, P]
    lo = torch.floor(centre)
    w1 = (centre - lo).unsqueeze(2).to(vol.dtype)  # [B, J, 1, P]
    taps = lo.long().unsqueeze(2) + torch.arange(-radius, radius + 2, device=vol.device).view(1, 1, -1, 1)
    gidx = base.unsqueeze(2) + taps.clamp(0, length - 1)  # [B, J, 2r+2, P]
    val = torch.gather(flat, 1, gidx.reshape(b, -1)).reshape(gidx.shape)
    val = val.masked_fill((taps < 0) | (taps >= length), 0.0)
    return torch.lerp(val[:, :, :-1], val[:, :, 1:], w1)


class TemporalCorr:
    """Temporal 1D pyramids of `f_wt`, `f_ht` and the outer-product lookup at the key times."""

    def __init__(self, f_wt: Tensor, f_ht: Tensor, levels: int = 2, radius: int = 4) -> None:
        self.levels = levels
        self.radius = radius
        self.vol_x = temporal_volumes(f_wt, levels)  # [B, N_a-1, W, W/2^l]
        self.vol_y = temporal_volumes(f_ht, levels)  # [B, N_a-1, H, H/2^l]
        self.num_anchors = f_wt.shape[1]

    def __call__(self, disp: Tensor, block: Tensor) -> Tensor:
        """Costs at the key times.

        disp `[B, J, 2, H, W]`: lookup offset (x, y) in 1/8-res px of each key time (sampled at `p + disp`
        in row p of the volume; `EmotiveNet._lookup_basis`); block `[B, J, H, W]` (long): 1-based
        sub-block `n` whose volume each key time samples. Returns `[B, J * levels * (2r+1)^2, H, W]`,
        ordered (key, level, dy, dx). Sub-block 1 has no volume (paper: `n = 2..N_a`) and gives zeros
        (`ModelConfig.first_block` decides whether that happens).
        """
        b, j, _, h, w = disp.shape
        r = self.radius
        dev, dt = disp.device, disp.dtype
        xs = torch.arange(w, device=dev)
        ys = torch.arange(h, device=dev)
        src_x = xs.repeat(h)  # pixel p = y * W + x
        src_y = ys.repeat_interleave(w)
        dx = disp[:, :, 0].reshape(b, j, h * w)
        dy = disp[:, :, 1].reshape(b, j, h * w)
        blk = block.reshape(b, j, h * w)
        has_vol = (blk >= 2).to(dt).unsqueeze(2)  # [B, J, 1, P]
        vidx = (blk - 2).clamp(min=0)
        out = []
        for level in range(self.levels):
            scale = 2.0**level
            sx = sample_rows(self.vol_x[level], vidx, src_x, (src_x.to(dt) + dx) / scale, r) * has_vol
            sy = sample_rows(self.vol_y[level], vidx, src_y, (src_y.to(dt) + dy) / scale, r)
            out.append(sy.unsqueeze(3) * sx.unsqueeze(2))  # [B, J, R(dy), R(dx), P]
        return torch.stack(out, dim=2).reshape(b, -1, h, w)  # (key, level, dy, dx) channels
