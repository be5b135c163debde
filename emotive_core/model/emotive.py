"""`EmotiveNet`: the EMoTive network of paper section 3, and its `uniform` / `spatial` variants.

Inputs are at sensor resolution; the net pads H and W up to multiples of 8 (zeros = no events)
and crops every output back. Internally control points live at 1/8 resolution in 1/8-res px.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from emotive_core.errors import EmotiveError
from emotive_core.model.config import ConfigError, ModelConfig
from emotive_core.model.corr import SpatialCorr, TemporalCorr
from emotive_core.model.extractor import SpatialEncoders
from emotive_core.model.temporal_encoder import TemporalEncoder
from emotive_core.model.update import UpdateBlock
from emotive_core.model.upsample import convex_upsample, nearest_upsample
from emotive_core.motion_in_depth import fuse_views_to_one, fusion_gains, motion_in_depth_from_values
from emotive_core.nurbs import (
    Trajectory,
    basis_functions,
    density_knots_and_weights,
    uniform_knots_and_weights,
)


class BatchError(EmotiveError):
    """A model input batch misses a key or has a tensor of the wrong shape."""


#: inference precisions: `fp32` (exact, the default) and `bf16` (convolutions in bfloat16 autocast with
#: channels-last weights; correlation, trajectories and motion in depth stay float32 as in RAFT's mixed
#: precision). On CPUs with AMX / AVX512-BF16 bf16 is several times faster (bench/model.py).
PRECISIONS = ("fp32", "bf16")


@dataclass
class EmotiveOutput:
    """One refinement's prediction at full resolution (batch `B`, sensor `H x W`).

    control_points `[B, N_c, 2, H, W]` px (P_1 = 0); knots `[B, m, H, W]`; weights `[B, N_c, H, W]`;
    key_times `[B, N_c, H, W]` (the taus of the temporal queries and of the MiD fusion);
    flow `[B, 2, H, W]` px = T(1); motion_in_depth `[B, 1, H, W]` = Z(1)/Z(0) (Algorithm 1 on the 1/8-res
    trajectories, convex-upsampled like the flow); mid_views `[B, J, H, W]` (training only, else None):
    each Algorithm 1 view converted to tau = 1, `(M_j - 1) / tau_j + 1`, upsampled the same way;
    mid_scale `[B, J, H, W]` px (training only, no gradient): each view's denominator length
    `|b_j| = |T'(tau_j) tau_j + T(tau_j)|`, nearest-upsampled (`|dM_j / dT|` is about `1 / |b_j|`);
    mid_motion `[B, 1, H, W]` px (the same): the fused M's counterpart `1 / sum_j (g_j / |b_j|)`,
    `g_j = dM / dM_j` of the fusion (losses.py, `mid_min_motion`).
    """

    control_points: Tensor
    knots: Tensor
    weights: Tensor
    key_times: Tensor
    flow: Tensor
    motion_in_depth: Tensor
    degree: int
    mid_views: Tensor | None = None
    mid_scale: Tensor | None = None
    mid_motion: Tensor | None = None

    def trajectory(self) -> Trajectory:
        """The per-pixel NURBS with pixel dims first: leading dims `[B, H, W]`."""
        return Trajectory(
            self.control_points.permute(0, 3, 4, 1, 2),
            self.weights.permute(0, 2, 3, 1),
            self.knots.permute(0, 2, 3, 1),
            self.degree,
        )


def flow_at(output: EmotiveOutput, tau: float | Tensor) -> Tensor:
    """Optical flow `T(tau)` px over `[0, tau]` of the window: `[B, 2, H, W]` (tau a float)."""
    disp = output.trajectory().at(float(tau))  # [B, H, W, 2]
    return disp.permute(0, 3, 1, 2)


def velocity_at(output: EmotiveOutput, taus: Tensor) -> Tensor:
    """`T'(tau)` px per unit tau at taus `[T]`: `[B, T, 2, H, W]`."""
    vel = output.trajectory().velocity(taus)  # [B, H, W, T, 2]
    return vel.permute(0, 3, 4, 1, 2)


def mid_views_at_keys(traj: Trajectory, key_times: Tensor, eps: float) -> Tensor:
    """Algorithm 1's views `M_j = Z(tau_j) / Z(0)` at per-pixel key times `[..., J]` in (0, 1]: `[..., J]`."""
    return mid_views_and_scale(traj, key_times, eps)[0]


def mid_views_and_scale(traj: Trajectory, key_times: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    """`(M_j, |b_j|)`, both `[..., J]`: the views of `mid_views_at_keys` and the length (px, detached) of
    each view's denominator vector `b_j = T'(tau_j) tau_j + T(tau_j)`; `|dM_j / dT|` is about `1 / |b_j|`."""
    taus = torch.cat([torch.zeros_like(key_times[..., :1]), key_times], dim=-1)
    curve, vel = traj.at_and_velocity(taus)  # [..., J+1, 2]
    disp, vel1 = curve[..., 1:, :], vel[..., 1:, :]
    mids = motion_in_depth_from_values(disp, vel[..., :1, :], vel1, key_times, eps)
    with torch.no_grad():
        scale = (vel1 * key_times.unsqueeze(-1) + disp).norm(dim=-1)
    return mids, scale


def fused_mid_at_keys(traj: Trajectory, key_times: Tensor, eps: float, fusion: str = "mean") -> Tensor:
    """Algorithm 1 at per-pixel key times `[..., J]` in (0, 1], fused to tau = 1 -> `[...]`
    (`fusion`: see `motion_in_depth.fuse_views_to_one`)."""
    return fuse_views_to_one(mid_views_at_keys(traj, key_times, eps), key_times, fusion)


def rational_basis(knots: Tensor, weights: Tensor, times: Tensor, degree: int) -> Tensor:
    """`R_i(t_j) = N_i(t_j) w_i / sum_k N_k(t_j) w_k` at times `[..., J]`: `[..., J, N_c]`."""
    nb = basis_functions(times, knots, degree) * weights.unsqueeze(-2)
    return nb / nb.sum(-1, keepdim=True)


def temporal_lookup_basis(
    knots: Tensor, weights: Tensor, blocks: Tensor, degree: int, num_anchors: int, temporal_offset: str
) -> Tensor:
    """Basis `[B, H8, W8, J, N_c]` of each temporal lookup's offset (linear in the control points).

    knots `[B, H8, W8, m]`, weights `[B, H8, W8, N_c]`; blocks `[B, J, H8, W8]` (long): the 1-based
    sub-block n whose volume (sub-block 1 against n, eq. 4) key j samples. temporal_offset "centres":
    `T(c_n) - T(c_1)`, `c_n = (n - 1/2) / N_a`, the motion between the centres of the two blocks the
    volume correlates; "key_time": `T(n / N_a)` (the first checkpoints; overshoots by about `T(1 / N_a)`).
    """
    blk = blocks.permute(0, 2, 3, 1).to(knots.dtype)  # [B, H8, W8, J]
    if temporal_offset == "key_time":
        return rational_basis(knots, weights, blk / num_anchors, degree)
    ref = torch.full_like(blk[..., :1], 0.5 / num_anchors)
    return rational_basis(knots, weights, (blk - 0.5) / num_anchors, degree) - rational_basis(
        knots, weights, ref, degree
    )


@dataclass
class CoarseState:
    """What a window leaves for the next one (1/8 res): the current window's feature map
    `[B, D_s, H8, W8]`, the refined free control points `[B, N_c - 1, 2, H8, W8]` (1/8-res px),
    knots `[B, H8, W8, m]` and weights `[B, H8, W8, N_c]`."""

    fmap: Tensor
    free: Tensor
    knots: Tensor
    weights: Tensor


class EmotiveNet(nn.Module):
    """The network; `forward(batch)` -> list of `EmotiveOutput`, one per refinement.

    batch keys (float32): `voxel_prev`, `voxel_curr` `[B, num_bins, H, W]`; for the temporal variants
    also `kymo_x [B, T_k, W]`, `kymo_y [B, T_k, H]` and (variant `emotive`) `density [B, N_a, ceil(H/8),
    ceil(W/8)]` (unsigned sub-block event density, from `density_map`).
    """

    def __init__(self, cfg: ModelConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or ModelConfig()
        cfg.validate()
        self.cfg = cfg
        self.precision = "fp32"
        self.degree = cfg.traj_degree
        self.n_ctrl = cfg.traj_ctrl
        r2 = (2 * cfg.corr_radius + 1) ** 2
        self.encoders = SpatialEncoders(
            cfg.num_bins,
            cfg.feature_dim,
            cfg.hidden_dim,
            cfg.context_dim,
            cfg.encoder_dims,
            cfg.feature_norm,
            cfg.context_norm,
            cfg.dropout,
        )
        self.temporal_encoder: TemporalEncoder | None = None
        temporal_planes = key_planes = 0
        if cfg.temporal:
            self.temporal_encoder = TemporalEncoder(
                cfg.kymo_bins,
                cfg.num_anchors,
                cfg.temporal_dim,
                cfg.temporal_encoder_dims,
                cfg.feature_norm,
                cfg.dropout,
            )
            temporal_planes = self.n_ctrl * cfg.corr_levels * r2
            key_planes = 2 * self.n_ctrl  # key times and weights of each query (our addition)
        self.update = UpdateBlock(
            cfg.hidden_dim,
            cfg.context_dim,
            cfg.corr_levels * r2,
            temporal_planes,
            key_planes,
            (self.n_ctrl - 1) * 2,
            cfg.corr_dims,
            cfg.temporal_corr_dims,
            cfg.ctrl_dims,
            cfg.head_dim,
        )

    # -- precision -------------------------------------------------------------------------------------
    def set_precision(self, precision: str) -> EmotiveNet:
        """`fp32` or `bf16` (see `PRECISIONS`); bf16 also moves the conv weights to channels-last. -> self."""
        if precision not in PRECISIONS:
            raise ConfigError(f"precision={precision!r}; expected one of {PRECISIONS}")
        fmt = torch.channels_last if precision == "bf16" else torch.contiguous_format
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                m.weight.data = m.weight.data.contiguous(memory_format=fmt)
        self.precision = precision
        return self

    def _amp(self, device: torch.device) -> contextlib.AbstractContextManager:
        if self.precision == "bf16":
            return torch.autocast(device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    # -- input handling ------------------------------------------------------------------------------
    def _check_batch(self, batch: dict[str, Tensor]) -> tuple[int, int, int]:
        cfg = self.cfg
        need = ["voxel_prev", "voxel_curr"]
        if cfg.temporal:
            need += ["kymo_x", "kymo_y"]
        if cfg.variant == "emotive":
            need.append("density")
        missing = [k for k in need if k not in batch]
        if missing:
            raise BatchError(f"batch misses {missing} (variant {cfg.variant!r} needs {need})")
        vp = batch["voxel_prev"]
        if vp.ndim != 4 or vp.shape[1] != cfg.num_bins:
            raise BatchError(f"voxel_prev must be [B, num_bins={cfg.num_bins}, H, W], got {list(vp.shape)}")
        if batch["voxel_curr"].shape != vp.shape:
            raise BatchError(f"voxel_curr {list(batch['voxel_curr'].shape)} != voxel_prev {list(vp.shape)}")
        b, _, h, w = vp.shape
        if cfg.temporal:
            for key, length in (("kymo_x", w), ("kymo_y", h)):
                shape = list(batch[key].shape)
                if shape != [b, cfg.kymo_bins, length]:
                    raise BatchError(f"{key} must be [B={b}, T_k={cfg.kymo_bins}, {length}], got {shape}")
        if cfg.variant == "emotive":
            want = [b, cfg.num_anchors, -(-h // 8), -(-w // 8)]
            if list(batch["density"].shape) != want:
                raise BatchError(
                    f"density must be {want} (ceil(H/8), ceil(W/8)), got {list(batch['density'].shape)}"
                )
        return b, h, w

    # -- forward ---------------------------------------------------------------------------------------
    def forward(
        self, batch: dict[str, Tensor], iters: int | None = None, all_outputs: bool = True
    ) -> list[EmotiveOutput]:
        """Refine `iters` (default `cfg.iters`) times; return every iteration's output, or only the last."""
        return self.refine(batch, iters, all_outputs)[0]

    def refine(
        self,
        batch: dict[str, Tensor],
        iters: int | None = None,
        all_outputs: bool = True,
        fmap_prev: Tensor | None = None,
        free_init: Tensor | None = None,
    ) -> tuple[list[EmotiveOutput], CoarseState]:
        """`forward` with the streaming hooks (emotive_core.model.streaming); also returns the coarse state.

        fmap_prev `[B, D_s, H8, W8]`: the previous window's feature map (then `voxel_prev` is not encoded
        again: one feature-encoder pass instead of two); free_init `[B, N_c - 1, 2, H8, W8]` (1/8-res px):
        the initial free control points (warm start) instead of `P^(0) = 0`. None/None = `forward`.
        """
        cfg = self.cfg
        iters = cfg.iters if iters is None else int(iters)
        if iters < 1:
            raise BatchError(f"iters={iters}; expected >= 1")
        b, h, w = self._check_batch(batch)
        ph, pw = (-h) % 8, (-w) % 8
        vp = F.pad(batch["voxel_prev"], (0, pw, 0, ph))
        vc = F.pad(batch["voxel_curr"], (0, pw, 0, ph))
        h8, w8 = (h + ph) // 8, (w + pw) // 8
        dev, dt = vp.device, vp.dtype

        amp = self.precision != "fp32"
        if amp:
            vp, vc = (v.contiguous(memory_format=torch.channels_last) for v in (vp, vc))
        with self._amp(dev):
            if fmap_prev is None:
                fmap_p, fmap_t = self.encoders.features(vp, vc)
            else:
                fmap_p, fmap_t = fmap_prev, self.encoders.fnet(vc)
            hidden, context = self.encoders.context(vc)
        if amp:  # RAFT's mixed precision: the correlation volumes and the GRU state in float32
            fmap_p, fmap_t, hidden, context = (x.float() for x in (fmap_p, fmap_t, hidden, context))
        fmap_curr = fmap_t
        corr_s = SpatialCorr(fmap_p, fmap_t, cfg.corr_levels, cfg.corr_radius)

        knots, weights, key_times, corr_t, blocks, key_info = self._trajectory_setup(
            batch, b, h8, w8, ph, pw, dev, dt
        )
        # rational basis of the lookup offsets, [B, H8, W8, J, N_c] (knots fixed over the refinements)
        rbasis = None
        if corr_t is not None and blocks is not None:  # both None without the temporal branch
            rbasis = temporal_lookup_basis(
                knots, weights, blocks, self.degree, cfg.num_anchors, cfg.temporal_offset
            )

        ys, xs = torch.meshgrid(
            torch.arange(h8, device=dev, dtype=dt), torch.arange(w8, device=dev, dtype=dt), indexing="ij"
        )
        base = torch.stack([xs, ys], dim=0).unsqueeze(0)  # [1, 2, H8, W8] (x, y)
        free = torch.zeros(b, self.n_ctrl - 1, 2, h8, w8, device=dev, dtype=dt)  # P^(0) = 0
        if free_init is not None:
            if tuple(free_init.shape) != tuple(free.shape):
                raise BatchError(f"free_init must be {list(free.shape)}, got {list(free_init.shape)}")
            free = free_init.to(dev, dt)
        outputs: list[EmotiveOutput] = []
        for it in range(iters):
            free = free.detach()  # RAFT: no gradient through the lookup positions of later iterations
            end = free[:, -1]  # clamped curve: T(1) = P_Nc
            costs = corr_s(base + end)
            temporal = None
            if corr_t is not None and rbasis is not None and blocks is not None:
                ctrl = torch.cat([torch.zeros_like(free[:, :1]), free], dim=1)  # [B, N_c, 2, H8, W8]
                disp = torch.einsum("bhwjn,bnchw->bjchw", rbasis, ctrl)  # lookup offsets, 1/8 px
                temporal = corr_t(disp, blocks)
            last = it == iters - 1
            with self._amp(dev):
                hidden, delta, mask = self.update(
                    hidden,
                    context,
                    costs,
                    temporal,
                    key_info,
                    free.reshape(b, -1, h8, w8),
                    with_mask=all_outputs or last,
                )
            if amp:  # back to float32 NCHW: the trajectory and upsampling math index channels directly
                hidden, delta = hidden.float(), delta.float().contiguous()
                mask = None if mask is None else mask.float().contiguous()
            free = free + delta.reshape(free.shape)
            if all_outputs or last:
                assert mask is not None
                outputs.append(self._full_res(free, mask, knots, weights, key_times, h, w))
        return outputs, CoarseState(fmap_curr, free.detach(), knots, weights)

    def _trajectory_setup(
        self,
        batch: dict[str, Tensor],
        b: int,
        h8: int,
        w8: int,
        ph: int,
        pw: int,
        dev: torch.device,
        dt: torch.dtype,
    ) -> tuple[Tensor, Tensor, Tensor, TemporalCorr | None, Tensor | None, Tensor | None]:
        """Knots `[B,H8,W8,m]`, weights `[B,H8,W8,N_c]`, key times `[B,H8,W8,J]`, temporal corr, the 1-based
        sub-block `[B,J,H8,W8]` (long) whose volume each key time looks up, key-time / weight planes."""
        cfg = self.cfg
        if not cfg.temporal:
            knots = torch.tensor([0.0, 0.0, 1.0, 1.0], device=dev, dtype=dt).expand(b, h8, w8, 4)
            weights = torch.ones(b, h8, w8, 2, device=dev, dtype=dt)
            key_times = torch.ones(b, h8, w8, 1, device=dev, dtype=dt)
            return knots, weights, key_times, None, None, None
        assert self.temporal_encoder is not None
        kx = F.pad(batch["kymo_x"], (0, pw))
        ky = F.pad(batch["kymo_y"], (0, ph))
        with self._amp(dev):
            f_wt, f_ht = self.temporal_encoder(kx, ky)
        f_wt, f_ht = f_wt.float(), f_ht.float()
        corr_t = TemporalCorr(f_wt, f_ht, cfg.corr_levels, cfg.corr_radius)
        if cfg.variant == "emotive":
            dens = batch["density"].to(dt).permute(0, 2, 3, 1)  # [B, H8, W8, N_a]
            if cfg.density_norm == "max":
                # Sec. 3.3.1 gives softmax(D_s) with no scale; raw D_s (event count products, 1e2..1e4)
                # makes softmax one-hot and the rational curve wild. Per-pixel max-normalised D_s keeps the
                # weights within a factor e; the top-k selection (order) is unchanged.
                dens = dens / dens.amax(-1, keepdim=True).clamp_min(1e-12)
            if cfg.density_temperature != 1.0:  # softmax(D_s / T): top-k order and knots unchanged
                dens = dens / cfg.density_temperature
            knots, weights, key_times = density_knots_and_weights(
                dens, self.n_ctrl, self.degree, exclude_first=cfg.first_block == "exclude"
            )
        else:
            knots, weights, key_times = uniform_knots_and_weights(
                (b, h8, w8), self.n_ctrl, self.degree, cfg.num_anchors, dtype=dt, device=dev
            )
        blocks = torch.round(key_times * cfg.num_anchors).long().permute(0, 3, 1, 2)  # 1-based i_j
        if cfg.first_block == "remap":  # sub-block 1 has no volume (eq. 4: n = 2..N_a): use volume 2
            blocks = blocks.clamp(min=2)
        key_info = torch.cat([key_times, weights], dim=-1).permute(0, 3, 1, 2).contiguous()
        return knots, weights, key_times, corr_t, blocks, key_info

    def _full_res(
        self, free: Tensor, mask: Tensor, knots: Tensor, weights: Tensor, key_times: Tensor, h: int, w: int
    ) -> EmotiveOutput:
        b, nf, _, h8, w8 = free.shape
        coarse = free.reshape(b, nf * 2, h8, w8) * 8.0  # 1/8-res px -> px
        if self.cfg.temporal:
            # Sec. 3.4 / Alg. 1 evaluated at 1/8 res, then convex-upsampled with the flow's mask (choice):
            # M is a ratio of derivatives; on the full-res curve the 8x8-constant knots and the tau_k / tau_i
            # fusion turned block edges into jumps. Upsampling M - 1 makes RAFT's zero padding M = 1 (no
            # motion, as for the flow) instead of 0; each M lies within its 3x3 coarse neighbours' range.
            views8, scale8 = self._coarse_views(free, knots, weights, key_times)  # [B, H8, W8, J] each
            mid8 = fuse_views_to_one(views8, key_times, self.cfg.mid_fusion)  # [B, H8, W8]
            coarse = torch.cat([coarse, mid8.unsqueeze(1) - 1.0], dim=1)
            if self.training:  # per-view M at tau = 1 for the view-consistency loss (losses.py)
                conv = (views8 - 1.0) / key_times
                coarse = torch.cat([coarse, conv.permute(0, 3, 1, 2)], dim=1)
        up = convex_upsample(coarse, mask, scale=1.0)  # one pass for control points and M, padded full res
        ctrl = torch.cat([torch.zeros_like(up[:, :2]), up[:, : nf * 2]], dim=1)
        ctrl = ctrl.reshape(b, nf + 1, 2, 8 * h8, 8 * w8)

        def near(x: Tensor) -> Tensor:  # [B, H8, W8, C] -> [B, C, H, W]
            return nearest_upsample(x.permute(0, 3, 1, 2))[..., :h, :w].contiguous()

        knots_f, weights_f, keys_f = near(knots), near(weights), near(key_times)
        flow = ctrl[:, -1, :, :h, :w]  # clamped curve: T(1) = P_Nc
        views, scale, motion = None, None, None
        if self.cfg.temporal:
            mid = 1.0 + up[:, nf * 2 : nf * 2 + 1, :h, :w]
            if self.training:  # the views were upsampled with M (above); their motion for the loss weights
                views = 1.0 + up[:, nf * 2 + 1 :, :h, :w]
                with torch.no_grad():
                    gains = fusion_gains(key_times, self.cfg.mid_fusion)
                    motion8 = 1.0 / (gains / scale8.clamp_min(1e-12)).sum(-1, keepdim=True)
                    scale, motion = near(scale8), near(motion8)
        else:
            # a linear trajectory has T'(0) = T'(1): eq. (mid) gives M = 1 exactly.
            mid = torch.ones(b, 1, h, w, device=flow.device, dtype=flow.dtype)
        ctrl = ctrl[..., :h, :w].contiguous()
        return EmotiveOutput(ctrl, knots_f, weights_f, keys_f, flow, mid, self.degree, views, scale, motion)

    def _coarse_views(
        self, free: Tensor, knots: Tensor, weights: Tensor, key_times: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Algorithm 1's views on the 1/8-res trajectories (control points x 8: full-res px, so `mid_eps`
        keeps its px^2 meaning) at the per-pixel key times: `(M_j, |b_j|)` `[B, H8, W8, J]` each."""
        ctrl = torch.cat([torch.zeros_like(free[:, :1]), free], dim=1) * 8.0  # [B, N_c, 2, H8, W8]
        traj = Trajectory(ctrl.permute(0, 3, 4, 1, 2), weights, knots, self.degree)
        return mid_views_and_scale(traj, key_times, self.cfg.mid_eps)


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
