"""EmotiveNet: shapes with padding, gradients, variants, cost lookups, MiD consistency, config I/O."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.interpolate import BSpline
from tiny_model import TINY as TINY_BASE
from torch import nn

from emotive_core.model import BatchError, ConfigError, EmotiveNet, ModelConfig, flow_at, load_config
from emotive_core.model.corr import SpatialCorr, TemporalCorr, avg_pool_2x2
from emotive_core.model.extractor import InstanceNorm
from emotive_core.model.upsample import convex_upsample, nearest_upsample
from emotive_core.motion_in_depth import fuse_motion_in_depth, motion_in_depth
from emotive_core.nurbs import Trajectory

TINY = TINY_BASE


def tiny_cfg(variant: str = "emotive", **kw: object) -> ModelConfig:
    return ModelConfig(variant=variant, **{**TINY, **kw})


def random_batch(cfg: ModelConfig, b: int, h: int, w: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = {
        "voxel_prev": torch.randn(b, cfg.num_bins, h, w, generator=g),
        "voxel_curr": torch.randn(b, cfg.num_bins, h, w, generator=g),
    }
    if cfg.temporal:
        out["kymo_x"] = torch.randn(b, cfg.kymo_bins, w, generator=g)
        out["kymo_y"] = torch.randn(b, cfg.kymo_bins, h, generator=g)
        out["density"] = torch.rand(b, cfg.num_anchors, -(-h // 8), -(-w // 8), generator=g) * 5
    return out


@pytest.mark.parametrize("variant", ["emotive", "uniform", "spatial"])
def test_shapes_and_finite_for_odd_sizes(variant: str) -> None:
    torch.manual_seed(0)
    cfg = tiny_cfg(variant)
    net = EmotiveNet(cfg)
    b, h, w = 2, 37, 53  # not multiples of 8: padded inside
    outs = net(random_batch(cfg, b, h, w), iters=3)
    assert len(outs) == 3
    nc, p = cfg.traj_ctrl, cfg.traj_degree
    for o in outs:
        assert o.control_points.shape == (b, nc, 2, h, w)
        assert o.knots.shape == (b, nc + p + 1, h, w)
        assert o.weights.shape == (b, nc, h, w)
        assert o.flow.shape == (b, 2, h, w)
        assert o.motion_in_depth.shape == (b, 1, h, w)
        for t in (o.control_points, o.knots, o.weights, o.flow, o.motion_in_depth):
            assert torch.isfinite(t).all()
        assert torch.all(o.control_points[:, 0] == 0)  # P_1 = 0
        torch.testing.assert_close(o.flow, flow_at(o, 1.0), atol=1e-4, rtol=1e-4)  # T(1) = flow
        assert torch.allclose(flow_at(o, 0.0), torch.zeros_like(o.flow), atol=1e-6)  # T(0) = 0
    last = net(random_batch(cfg, b, h, w), iters=3, all_outputs=False)
    assert len(last) == 1
    torch.testing.assert_close(last[0].flow, outs[-1].flow, atol=1e-5, rtol=1e-5)
    if variant == "spatial":
        assert torch.all(outs[-1].motion_in_depth == 1)


@pytest.mark.parametrize("variant", ["emotive", "spatial"])
def test_gradients_reach_every_parameter(variant: str) -> None:
    torch.manual_seed(1)
    cfg = tiny_cfg(variant)
    net = EmotiveNet(cfg)
    outs = net(random_batch(cfg, 2, 24, 32, seed=3), iters=3)
    loss = sum(o.flow.abs().mean() + (o.motion_in_depth - 1).abs().mean() for o in outs)
    loss.backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not missing, f"no gradient reaches {missing}"


def test_uniform_variant_is_a_clamped_bspline() -> None:
    torch.manual_seed(2)
    cfg = tiny_cfg("uniform", num_ctrl=5, degree=3)
    net = EmotiveNet(cfg).double()
    batch = {k: v.double() for k, v in random_batch(cfg, 1, 16, 24).items()}
    out = net(batch, iters=2)[-1]
    expected_knots = torch.tensor([0, 0, 0, 0, 0.5, 1, 1, 1, 1], dtype=torch.float64)
    assert torch.all(out.knots == expected_knots.view(1, -1, 1, 1))
    assert torch.all(out.weights == 1)
    taus = np.linspace(0, 1, 9)
    for y, x in [(0, 0), (7, 11), (15, 23)]:
        ctrl = out.control_points[0, :, :, y, x].detach().numpy()  # [5, 2]
        ref = BSpline(expected_knots.numpy(), ctrl, 3)(taus)  # scipy, non-rational
        got = np.stack([flow_at(out, t)[0, :, y, x].detach().numpy() for t in taus])
        np.testing.assert_allclose(got, ref, atol=1e-9)


def _reference_temporal_lookup(f_wt, f_ht, disp, block, levels, r):
    """Explicit 4D volume C_t(n, ys, xs, yt, xt) = C_ht(n, ys, yt) C_wt(n, xs, xt), pooled in 2D, sampled
    bilinearly with grid_sample at p + T(t_j) + delta; zeros for sub-block 1."""
    b, na, d, w = f_wt.shape
    h = f_ht.shape[-1]
    c_wt = torch.einsum("bci,bncj->bnij", f_wt[:, 0], f_wt[:, 1:]) / d  # [B, N_a-1, W, W]
    c_ht = torch.einsum("bci,bncj->bnij", f_ht[:, 0], f_ht[:, 1:]) / d
    c4 = torch.einsum("bnkl,bnij->bnkilj", c_ht, c_wt)  # [B, N_a-1, H(src), W(src), H(tgt), W(tgt)]
    j = disp.shape[1]
    out = torch.zeros(b, j, levels, (2 * r + 1) ** 2, h, w, dtype=f_wt.dtype)
    off = torch.arange(-r, r + 1, dtype=f_wt.dtype)
    for bi in range(b):
        for ji in range(j):
            for y in range(h):
                for x in range(w):
                    n = int(block[bi, ji, y, x])
                    if n < 2:
                        continue
                    img = c4[bi, n - 2, y, x][None, None]  # [1, 1, H, W]
                    for lv in range(levels):
                        if lv:
                            img = F.avg_pool2d(img, 2, 2)
                        hl, wl = img.shape[-2:]
                        cx = (x + disp[bi, ji, 0, y, x]) / 2**lv
                        cy = (y + disp[bi, ji, 1, y, x]) / 2**lv
                        gy, gx = torch.meshgrid(cy + off, cx + off, indexing="ij")
                        grid = torch.stack([2 * gx / (wl - 1) - 1, 2 * gy / (hl - 1) - 1], -1)[None]
                        s = F.grid_sample(
                            img, grid, mode="bilinear", padding_mode="zeros", align_corners=True
                        )
                        out[bi, ji, lv, :, y, x] = s.reshape(-1)
    return out.reshape(b, -1, h, w)


def test_temporal_lookup_equals_explicit_outer_product() -> None:
    g = torch.Generator().manual_seed(5)
    b, na, d, h, w, j, levels, r = 1, 4, 3, 6, 7, 3, 2, 2
    f_wt = torch.randn(b, na, d, w, generator=g, dtype=torch.float64)
    f_ht = torch.randn(b, na, d, h, generator=g, dtype=torch.float64)
    disp = torch.randn(b, j, 2, h, w, generator=g, dtype=torch.float64) * 2.5
    block = torch.randint(1, na + 1, (b, j, h, w), generator=g)
    got = TemporalCorr(f_wt, f_ht, levels, r)(disp, block)
    ref = _reference_temporal_lookup(f_wt, f_ht, disp, block, levels, r)
    assert got.shape == ref.shape == (b, j * levels * (2 * r + 1) ** 2, h, w)
    assert torch.count_nonzero(ref) > 0.3 * ref.numel()
    torch.testing.assert_close(got, ref, atol=1e-10, rtol=1e-10)


def test_spatial_lookup_centre_is_the_feature_dot_product() -> None:
    g = torch.Generator().manual_seed(6)
    f1 = torch.randn(2, 5, 6, 7, generator=g, dtype=torch.float64)
    f2 = torch.randn(2, 5, 6, 7, generator=g, dtype=torch.float64)
    corr = SpatialCorr(f1, f2, levels=1, radius=1)
    ys, xs = torch.meshgrid(torch.arange(6.0), torch.arange(7.0), indexing="ij")
    base = torch.stack([xs, ys]).unsqueeze(0).expand(2, 2, 6, 7).double()
    out = corr(base)  # [B, 9, H, W], window (dy, dx) y-major
    torch.testing.assert_close(out[:, 4], (f1 * f2).sum(1) / 5)  # paper eq. 3: divided by D_s
    # tap (dy=0, dx=+1): f1 at p . f2 at p + (1, 0)
    torch.testing.assert_close(out[:, 5, :, :-1], (f1[..., :-1] * f2[..., 1:]).sum(1) / 5)
    # a half-pixel shift is the mean of two taps (bilinear)
    half = corr(base + torch.tensor([0.5, 0.0]).view(1, 2, 1, 1).double())
    torch.testing.assert_close(half[:, 4, :, :-1], 0.5 * (out[:, 4, :, :-1] + out[:, 5, :, :-1]))


def test_convex_upsampling_of_a_constant_field() -> None:
    x = torch.full((1, 2, 3, 4), 1.5)
    x[:, 1] = -0.25
    mask = torch.randn(1, 9 * 64, 3, 4)
    up = convex_upsample(x, mask)
    assert up.shape == (1, 2, 24, 32)
    # interior fine pixels: all 3x3 neighbours exist, so the convex combination is the constant x 8
    inner = up[..., 8:16, 8:24]
    torch.testing.assert_close(inner[:, 0], torch.full_like(inner[:, 0], 12.0))
    torch.testing.assert_close(inner[:, 1], torch.full_like(inner[:, 1], -2.0))


@pytest.mark.parametrize("fusion", ["mean", "lsq"])
def test_motion_in_depth_matches_the_math_core(fusion: str) -> None:
    torch.manual_seed(4)
    cfg = tiny_cfg("emotive", mid_fusion=fusion)
    net = EmotiveNet(cfg).double()
    batch = {k: v.double() for k, v in random_batch(cfg, 1, 16, 24, seed=9).items()}
    seen: dict[str, torch.Tensor] = {}
    coarse_views = net._coarse_views

    def record(free, knots, weights, key_times):  # the 1/8-res trajectories of the last refinement
        seen.update(free=free, knots=knots, weights=weights, keys=key_times)
        views, scale = coarse_views(free, knots, weights, key_times)
        seen.update(views=views, scale=scale)
        return views, scale

    net._coarse_views = record  # type: ignore[method-assign]
    with torch.no_grad():
        out = net(batch, iters=2)[-1]
    assert out.flow.abs().max() > 1e-3  # a non-trivial trajectory
    mid8 = torch.zeros(2, 3, dtype=torch.float64)  # Algorithm 1 per coarse pixel, from the math core
    for y in range(2):
        for x in range(3):
            cp = torch.cat([torch.zeros(1, 2, dtype=torch.float64), seen["free"][0, :, :, y, x]]) * 8.0
            px = Trajectory(cp, seen["weights"][0, y, x], seen["knots"][0, y, x], cfg.traj_degree)
            keys = seen["keys"][0, y, x].tolist()
            mids = torch.stack([motion_in_depth(px, tau1=t, eps=cfg.mid_eps) for t in keys])
            torch.testing.assert_close(seen["views"][0, y, x], mids, atol=1e-9, rtol=1e-9)
            disp, vel = px.at_and_velocity(keys)  # |b_j| = |T'(tau_j) tau_j + T(tau_j)|
            b = vel * torch.tensor(keys, dtype=torch.float64).unsqueeze(-1) + disp
            torch.testing.assert_close(seen["scale"][0, y, x], b.norm(dim=-1), atol=1e-9, rtol=1e-9)
            if fusion == "mean":
                mid8[y, x] = fuse_motion_in_depth(mids, keys, tau_k=1.0)
            else:  # least-squares slope of M_i - 1 over tau_i, written out
                t = torch.tensor(keys, dtype=torch.float64)
                mid8[y, x] = 1 + ((mids - 1) * t).sum() / (t * t).sum()
    assert (mid8 - 1).abs().max() > 1e-6
    # full res: a convex combination of the 3x3 coarse neighbours (outside the image: M = 1, no motion)
    full = out.motion_in_depth[0, 0]
    padded = F.pad(mid8, (1, 1, 1, 1), value=1.0)
    for y, x in [(0, 0), (7, 9), (12, 20), (15, 23)]:
        hood = padded[y // 8 : y // 8 + 3, x // 8 : x // 8 + 3]
        assert hood.min() - 1e-12 <= full[y, x] <= hood.max() + 1e-12


@pytest.mark.parametrize("first_block", ["remap", "exclude"])
def test_density_variant_uses_the_density(first_block: str) -> None:
    torch.manual_seed(7)
    cfg = tiny_cfg("emotive", first_block=first_block)
    net = EmotiveNet(cfg)
    batch = random_batch(cfg, 1, 16, 16)
    batch["density"] = torch.zeros(1, 6, 2, 2)
    batch["density"][..., 0, 0] = torch.tensor([9.0, 0, 8, 0, 7, 6]).view(1, 6)  # picks blocks 1,3,5,6 + tie
    out = net(batch, iters=1)[-1]
    keys = out.key_times[0, :, 0, 0] * 6
    if first_block == "remap":  # top 5 of all 6; tie at 0: the earlier block 2
        torch.testing.assert_close(keys, torch.tensor([1.0, 2, 3, 5, 6]))
    else:  # 5 of the 5 blocks 2..6: the keys are fixed, the weights follow the density
        torch.testing.assert_close(keys, torch.tensor([2.0, 3, 4, 5, 6]))
        w = out.weights[0, :, 0, 0]
        assert w[1] > w[3] > w[0] == w[2]  # blocks 3 (8) > 5 (7) > 2, 4 (0)
    assert torch.all(out.key_times[0, :, 0, 0] == out.key_times[0, :, 7, 7])  # nearest inside a block


def test_batch_errors_name_the_problem() -> None:
    cfg = tiny_cfg("emotive")
    net = EmotiveNet(cfg)
    batch = random_batch(cfg, 1, 16, 16)
    del batch["density"]
    with pytest.raises(BatchError, match="density"):
        net(batch)
    batch = random_batch(cfg, 1, 16, 16)
    batch["kymo_x"] = batch["kymo_x"][:, :10]
    with pytest.raises(BatchError, match="kymo_x"):
        net(batch)


def test_config_round_trip_and_errors(tmp_path) -> None:
    cfg = ModelConfig(variant="uniform", iters=4, encoder_dims=(8, 8, 8))
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    cfg.to_yaml(tmp_path / "c.yaml")
    assert ModelConfig.from_yaml(tmp_path / "c.yaml") == cfg
    paper = load_config("emotive")
    assert (paper.num_bins, paper.kymo_bins, paper.num_anchors, paper.degree, paper.num_ctrl) == (
        7,
        120,
        6,
        3,
        5,
    )
    assert (paper.corr_radius, paper.corr_levels, paper.iters) == (4, 2, 6)
    ref = load_config("eraft_reference")
    assert (ref.variant, ref.corr_levels, ref.iters, ref.num_bins) == ("spatial", 4, 12, 15)
    with pytest.raises(ConfigError, match="variant"):
        ModelConfig(variant="raft")
    with pytest.raises(ConfigError, match="bogus"):
        ModelConfig.from_dict({"bogus": 1})
    with pytest.raises(ConfigError, match="num_ctrl"):
        ModelConfig(num_ctrl=3, degree=3)
    with pytest.raises(ConfigError, match="kymo_bins"):
        ModelConfig(kymo_bins=100)


@pytest.mark.parametrize("shape", [(5, 1, 12, 16), (2, 3, 7, 9)])
def test_pyramid_pooling_equals_avg_pool2d(shape: tuple[int, ...]) -> None:
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    torch.testing.assert_close(avg_pool_2x2(x), F.avg_pool2d(x, 2, stride=2), atol=1e-15, rtol=0)


@pytest.mark.parametrize("shape", [(2, 6, 9, 11), (3, 4, 13)])
def test_instance_norm_equals_torch_instance_norm(shape: tuple[int, ...]) -> None:
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(2), dtype=torch.float64) * 3 + 1
    ref = (nn.InstanceNorm2d if len(shape) == 4 else nn.InstanceNorm1d)(shape[1])(x)
    torch.testing.assert_close(InstanceNorm(shape[1])(x), ref, atol=1e-12, rtol=0)
    cl = x.contiguous(memory_format=torch.channels_last) if len(shape) == 4 else x
    torch.testing.assert_close(InstanceNorm(shape[1])(cl), ref, atol=1e-12, rtol=0)


@pytest.mark.parametrize("variant", ["emotive", "spatial"])
def test_bf16_precision_is_close_to_fp32_and_switches_back(variant: str) -> None:
    torch.manual_seed(3)
    cfg = tiny_cfg(variant)
    net = EmotiveNet(cfg).eval()
    batch = random_batch(cfg, 1, 40, 56, seed=3)
    with torch.inference_mode():
        ref = net(batch, iters=3, all_outputs=False)[-1]
        net.set_precision("bf16")
        assert net.precision == "bf16"
        got = net(batch, iters=3, all_outputs=False)[-1]
        net.set_precision("fp32")
        again = net(batch, iters=3, all_outputs=False)[-1]
    assert got.flow.dtype == got.motion_in_depth.dtype == torch.float32
    assert torch.isfinite(got.flow).all() and torch.isfinite(got.motion_in_depth).all()
    assert ref.flow.abs().max() > 1e-2  # a non-trivial prediction to compare
    # bfloat16 keeps 8 bits of mantissa: the flow agrees to a few percent of its range, not exactly
    err = (got.flow - ref.flow).abs().max() / ref.flow.abs().max()
    assert 0 < err < 0.1
    torch.testing.assert_close(again.flow, ref.flow, atol=0, rtol=0)  # fp32 again: bit-identical
    with pytest.raises(ConfigError, match="precision"):
        net.set_precision("fp16")


def test_nearest_upsampling_repeats_each_value() -> None:
    x = torch.arange(2 * 3 * 4 * 5, dtype=torch.float32).reshape(2, 3, 4, 5)
    ref = x.repeat_interleave(8, dim=-2).repeat_interleave(8, dim=-1)
    assert torch.equal(nearest_upsample(x), ref)
    assert nearest_upsample(x, 2)[1, 2, 7, 9] == x[1, 2, 3, 4]


def test_density_temperature_flattens_the_weights_only() -> None:
    torch.manual_seed(3)
    base = random_batch(tiny_cfg("emotive"), 1, 16, 24)
    outs = {}
    for temp in (1.0, 16.0):
        net = EmotiveNet(tiny_cfg("emotive", density_temperature=temp))
        outs[temp] = net(base, iters=1)[-1]
    assert torch.equal(outs[1.0].knots, outs[16.0].knots)  # top-k order and knots do not move
    assert torch.equal(outs[1.0].key_times, outs[16.0].key_times)
    for temp, out in outs.items():
        ratio = out.weights.amax(1) / out.weights.amin(1)  # max-normalised D_s lies in [0, 1]
        assert float(ratio.max()) <= np.exp(1.0 / temp) * (1 + 1e-6)
    assert float((outs[1.0].weights.amax(1) / outs[1.0].weights.amin(1)).max()) > np.exp(1 / 16)
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(ConfigError, match="density_temperature"):
            ModelConfig(density_temperature=bad)


def test_per_view_outputs_in_training_average_to_the_fused_mid() -> None:
    torch.manual_seed(8)
    cfg = tiny_cfg("emotive")  # mean fusion: the mean of the converted views is Algorithm 1's M
    net = EmotiveNet(cfg).double()
    batch = {k: v.double() for k, v in random_batch(cfg, 2, 16, 24, seed=3).items()}
    outs = net.train()(batch, iters=2)
    for out in outs:
        assert out.mid_views is not None and out.mid_views.shape == (2, cfg.num_ctrl, 16, 24)
        torch.testing.assert_close(out.mid_views.mean(1, keepdim=True), out.motion_in_depth)
        assert out.mid_scale is not None and out.mid_scale.shape == out.mid_views.shape
        assert not out.mid_scale.requires_grad and bool((out.mid_scale >= 0).all())
        assert torch.equal(out.mid_scale[..., :8, :8], out.mid_scale[..., :1, :1].expand(-1, -1, 8, 8))
        # the fused M's motion: 1 / sum_j (|dM / dM_j| / |b_j|), mean fusion: dM / dM_j = 1 / (J tau_j)
        gains = 1.0 / (out.key_times * cfg.num_ctrl)
        torch.testing.assert_close(out.mid_motion, 1.0 / (gains / out.mid_scale).sum(1, keepdim=True))
    with torch.no_grad():
        last = net.eval()(batch, iters=1)[-1]
        assert last.mid_views is None and last.mid_scale is None and last.mid_motion is None  # inference
    assert EmotiveNet(tiny_cfg("spatial")).train()(random_batch(tiny_cfg("spatial"), 1, 16, 16),
                                                  iters=1)[-1].mid_views is None
