"""RAFT/E-RAFT BasicEncoder, written once for 2D (voxels) and 1D (kymograph sub-blocks).

Stride 8 in total: a 7-tap stride-2 stem, then three residual stages (strides 1, 2, 2).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class InstanceNorm(nn.Module):
    """Instance normalisation without affine or running stats (RAFT's), for `[N, C, *S]` maps.

    Computed as a group norm with one group per channel: the same values as `nn.InstanceNorm2d`, but
    channels-last inputs stay channels-last (the bf16 CPU path), where instance_norm copies to NCHW.
    """

    def __init__(self, channels: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.channels = channels
        self.eps = eps

    def forward(self, x: Tensor) -> Tensor:
        return F.group_norm(x, self.channels, eps=self.eps)


def _norm(kind: str, channels: int, dim: int) -> nn.Module:
    """Normalisation layer for 1D or 2D maps."""
    if kind == "instance":
        return InstanceNorm(channels)
    if kind == "batch":
        return nn.BatchNorm2d(channels) if dim == 2 else nn.BatchNorm1d(channels)
    if kind == "group":
        return nn.GroupNorm(max(1, channels // 8), channels)
    return nn.Identity()


def _conv(dim: int) -> type[nn.Module]:
    return nn.Conv2d if dim == 2 else nn.Conv1d


class ResidualBlock(nn.Module):
    """RAFT's residual block: two 3-tap convs, optional stride-2 shortcut projection."""

    def __init__(self, c_in: int, c_out: int, norm: str, stride: int, dim: int) -> None:
        super().__init__()
        conv = _conv(dim)
        self.conv1 = conv(c_in, c_out, 3, padding=1, stride=stride)
        self.conv2 = conv(c_out, c_out, 3, padding=1)
        self.norm1 = _norm(norm, c_out, dim)
        self.norm2 = _norm(norm, c_out, dim)
        self.relu = nn.ReLU(inplace=True)
        self.down: nn.Module | None = None
        if stride != 1 or c_in != c_out:
            self.down = nn.Sequential(conv(c_in, c_out, 1, stride=stride), _norm(norm, c_out, dim))

    def forward(self, x: Tensor) -> Tensor:
        y = self.relu(self.norm1(self.conv1(x)))
        y = self.relu(self.norm2(self.conv2(y)))
        if self.down is not None:
            x = self.down(x)
        return self.relu(x + y)


class BasicEncoder(nn.Module):
    """Input `[N, C_in, *S]` -> features `[N, C_out, *ceil(S / 8)]` (`dim` = number of spatial axes)."""

    def __init__(
        self,
        c_in: int,
        c_out: int,
        dims: tuple[int, int, int] = (64, 96, 128),
        norm: str = "instance",
        dropout: float = 0.0,
        dim: int = 2,
    ) -> None:
        super().__init__()
        conv = _conv(dim)
        d1, d2, d3 = dims
        self.stem = nn.Sequential(
            conv(c_in, d1, 7, stride=2, padding=3), _norm(norm, d1, dim), nn.ReLU(inplace=True)
        )
        self.layer1 = nn.Sequential(ResidualBlock(d1, d1, norm, 1, dim), ResidualBlock(d1, d1, norm, 1, dim))
        self.layer2 = nn.Sequential(ResidualBlock(d1, d2, norm, 2, dim), ResidualBlock(d2, d2, norm, 1, dim))
        self.layer3 = nn.Sequential(ResidualBlock(d2, d3, norm, 2, dim), ResidualBlock(d3, d3, norm, 1, dim))
        self.out = conv(d3, c_out, 1)
        self.dropout = (nn.Dropout2d(dropout) if dim == 2 else nn.Dropout1d(dropout)) if dropout > 0 else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.Conv1d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d | nn.BatchNorm1d | nn.GroupNorm):
                if m.weight is not None:
                    nn.init.ones_(m.weight)
                    nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> Tensor:
        x = self.layer3(self.layer2(self.layer1(self.stem(x))))
        x = self.out(x)
        if self.dropout is not None and self.training:
            x = self.dropout(x)
        return x


class SpatialEncoders(nn.Module):
    """Feature encoder (on `V_p` and `V_t`, shared weights) and context encoder (on `V_t`), 1/8 res.

    voxels `[B, num_bins, H, W]` (H, W multiples of 8) -> features `[B, D_s, H/8, W/8]`;
    context -> (hidden `tanh`, context `relu`) `[B, hidden_dim, H/8, W/8]`, `[B, context_dim, H/8, W/8]`.
    """

    def __init__(
        self,
        num_bins: int,
        feature_dim: int,
        hidden_dim: int,
        context_dim: int,
        dims: tuple[int, int, int],
        feature_norm: str,
        context_norm: str,
        dropout: float,
    ) -> None:
        super().__init__()
        self.hidden_dim = hidden_dim
        self.fnet = BasicEncoder(num_bins, feature_dim, dims, feature_norm, dropout, dim=2)
        self.cnet = BasicEncoder(num_bins, hidden_dim + context_dim, dims, context_norm, dropout, dim=2)

    def features(self, voxel_prev: Tensor, voxel_curr: Tensor) -> tuple[Tensor, Tensor]:
        """Both windows through the feature encoder in one batch."""
        f = self.fnet(torch.cat([voxel_prev, voxel_curr], dim=0))
        return f.chunk(2, dim=0)

    def context(self, voxel_curr: Tensor) -> tuple[Tensor, Tensor]:
        """Initial GRU hidden state and the context features."""
        c = self.cnet(voxel_curr)
        net, inp = torch.split(c, [self.hidden_dim, c.shape[1] - self.hidden_dim], dim=1)
        return torch.tanh(net), torch.relu(inp)
