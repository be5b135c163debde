"""The temporal lookup's time offset and the key times in sub-block 1 (issue 17, paper eq. 4-5)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tiny_model import TINY

from emotive_core.model.config import ConfigError, ModelConfig
from emotive_core.model.corr import TemporalCorr
from emotive_core.model.emotive import EmotiveNet, temporal_lookup_basis
from emotive_core.nurbs import (
    Trajectory,
    density_knots_and_weights,
    uniform_knots_and_weights,
)

N_A, N_C, DEG = 6, 5, 3


def _greville(knots: torch.Tensor) -> torch.Tensor:
    """Greville abscissae `[..., N_c]`: control points `v * xi_i` give the exact line `T(t) = v t`."""
    n = knots.shape[-1] - DEG - 1
    return torch.stack([knots[..., i + 1 : i + 1 + DEG].mean(-1) for i in range(n)], dim=-1)


def _linear_lookups(speed: float, blocks: list[int], offset: str, w: int = 1) -> torch.Tensor:
    """Lookup offsets (x) `[J, W]` of the line `T(t) = speed t` (1/8-res px) for the given sub-blocks."""
    knots, weights, _ = uniform_knots_and_weights((1, 1, w), N_C, DEG, N_A, dtype=torch.float64)
    ctrl = speed * _greville(knots)  # [1, 1, W, N_c]
    blk = torch.tensor(blocks).view(1, -1, 1, 1).expand(1, len(blocks), 1, w)
    basis = temporal_lookup_basis(knots, weights, blk, DEG, N_A, offset)  # [1, 1, W, J, N_c]
    return torch.einsum("bhwjn,bhwn->jw", basis, ctrl)


def test_lookup_offset_is_the_motion_between_block_centres() -> None:
    # the case: an edge moving 60 px per window (7.5 px at 1/8 res); sub-block n's volume
    # correlates sub-blocks 1 and n, whose centres are (n - 1) / 6 apart: true match at 10 (n - 1) px
    got = _linear_lookups(60.0 / 8, [2, 3, 4, 5, 6], "centres")[:, 0] * 8
    assert torch.allclose(got, torch.tensor([10.0, 20, 30, 40, 50], dtype=got.dtype), atol=1e-9)
    old = _linear_lookups(60.0 / 8, [2, 3, 4, 5, 6], "key_time")[:, 0] * 8
    assert torch.allclose(old, torch.tensor([20.0, 30, 40, 50, 60], dtype=old.dtype), atol=1e-9)


def test_lookup_offset_on_a_curved_rational_trajectory() -> None:
    # independent reference: Trajectory.at at the two block centres (another code path of nurbs.py)
    g = torch.Generator().manual_seed(3)
    dens = torch.rand(2, 3, 4, N_A, generator=g, dtype=torch.float64)
    knots, weights, key_times = density_knots_and_weights(dens, N_C, DEG)
    ctrl = torch.randn(2, N_C, 2, 3, 4, generator=g, dtype=torch.float64) * 5
    ctrl[:, 0] = 0
    blocks = torch.round(key_times * N_A).long().clamp(min=2).permute(0, 3, 1, 2)  # [B, J, H, W]
    basis = temporal_lookup_basis(knots, weights, blocks, DEG, N_A, "centres")
    got = torch.einsum("bhwjn,bnchw->bhwjc", basis, ctrl)
    traj = Trajectory(ctrl.permute(0, 3, 4, 1, 2), weights, knots, DEG)
    want = torch.empty_like(got)
    blk = blocks.permute(0, 2, 3, 1)
    for n in range(2, N_A + 1):
        d = traj.at((n - 0.5) / N_A) - traj.at(0.5 / N_A)  # [B, H, W, 2]
        hit = blk == n
        want[hit] = d.unsqueeze(3).expand_as(want)[hit]
    assert torch.allclose(got, want, atol=1e-10)


@pytest.mark.parametrize(("offset", "tap_shift"), [("centres", 0), ("key_time", -2)])
def test_temporal_lookup_lands_on_the_true_match(offset: str, tap_shift: int) -> None:
    # an edge moving 12 px per window at 1/8 res (2 px per sub-block); one-hot features at its position in
    # each sub-block, so row p of volume n peaks at p + 2 (n - 1), the true match
    w, r, x0 = 40, 4, 6
    feat_x = torch.zeros(1, N_A, 1, w)
    for n in range(1, N_A + 1):
        feat_x[0, n - 1, 0, x0 + 2 * (n - 1)] = 1.0
    feat_y = torch.ones(1, N_A, 1, 1)
    corr = TemporalCorr(feat_x, feat_y, levels=1, radius=r)
    dx = _linear_lookups(12.0, [2, 3, 4, 5, 6], offset, w).float()  # [J, W]
    disp = torch.stack([dx, torch.zeros_like(dx)], dim=1).view(1, 5, 2, 1, w)
    blocks = torch.tensor([2, 3, 4, 5, 6]).view(1, 5, 1, 1).expand(1, 5, 1, w)
    win = corr(disp, blocks).view(5, 2 * r + 1, 2 * r + 1, w)[:, r, :, x0]  # dy = 0 row, pixel p = x0
    peak = win.argmax(-1) - r
    assert peak.tolist() == [tap_shift] * 5
    assert torch.allclose(win.amax(-1), torch.ones(5))


def _net(**changes) -> EmotiveNet:
    torch.manual_seed(0)
    return EmotiveNet(ModelConfig(**TINY, **changes)).eval()


def _setup(net: EmotiveNet, density: torch.Tensor):
    b, _, h8, w8 = density.shape
    batch = {"kymo_x": torch.randn(b, 24, 8 * w8), "kymo_y": torch.randn(b, 24, 8 * h8), "density": density}
    return net._trajectory_setup(batch, b, h8, w8, 0, 0, torch.device("cpu"), torch.float32)


def test_key_times_in_sub_block_1() -> None:
    dens = torch.tensor([9.0, 1, 2, 3, 4, 5]).view(1, N_A, 1, 1).expand(1, N_A, 2, 3).contiguous()
    _, _, keys, corr_t, blocks, _ = _setup(_net(first_block="zeros"), dens)
    assert blocks[0, :, 0, 0].tolist() == [1, 3, 4, 5, 6]  # the densest sub-block 1 is selected
    ctrl = torch.randn(1, 5, 2, 2, 3)
    disp = ctrl  # any offsets: a key time in sub-block 1 has no volume
    costs = corr_t(disp, blocks).view(1, 5, -1, 2, 3)
    assert costs[:, 0].abs().max() == 0 and costs[:, 1:].abs().max() > 0
    # remap: same key times (knots), sub-block 1 looked up in volume 2, equal to asking volume 2 directly
    _, _, keys_r, corr_r, blocks_r, _ = _setup(_net(first_block="remap"), dens)
    assert torch.equal(keys_r, keys)
    assert blocks_r[0, :, 0, 0].tolist() == [2, 3, 4, 5, 6]
    want = corr_r(disp, torch.full_like(blocks_r, 2)).view(1, 5, -1, 2, 3)[:, 0]
    assert torch.equal(corr_r(disp, blocks_r).view(1, 5, -1, 2, 3)[:, 0], want)
    assert want.abs().max() > 0
    # exclude: sub-block 1 is never selected, so the key times move
    _, _, keys_e, _, blocks_e, _ = _setup(_net(first_block="exclude"), dens)
    assert blocks_e[0, :, 0, 0].tolist() == [2, 3, 4, 5, 6]
    assert torch.allclose(keys_e[0, 0, 0], torch.tensor([2.0, 3, 4, 5, 6]) / N_A)


def test_exclude_first_selects_the_densest_later_sub_blocks() -> None:
    dens = torch.tensor([[9.0, 1, 7, 3, 8, 5]])
    _, _, keys = density_knots_and_weights(dens, 4, DEG, exclude_first=True)
    assert (keys * N_A).round().tolist() == [[3.0, 4, 5, 6]]
    _, _, keys = density_knots_and_weights(dens, 4, DEG)
    assert (keys * N_A).round().tolist() == [[1.0, 3, 5, 6]]
    with pytest.raises(ConfigError, match="first_block='exclude'"):
        ModelConfig(num_anchors=5, num_ctrl=5, kymo_bins=120, first_block="exclude")


def test_stored_configs_without_the_fields_keep_the_old_lookup() -> None:
    new = ModelConfig()
    assert new.temporal_offset == "centres"
    stored = {k: v for k, v in new.to_dict().items() if k not in ("temporal_offset", "first_block")}
    old = ModelConfig.from_stored(stored)
    assert (old.temporal_offset, old.first_block) == ("key_time", "zeros")
    assert ModelConfig.from_stored(new.to_dict()) == new  # a stored field decides
    with pytest.raises(ConfigError, match="temporal_offset"):
        ModelConfig(temporal_offset="ends")
    with pytest.raises(ConfigError, match="first_block"):
        ModelConfig(first_block="drop")


def test_the_shipped_checkpoint_keeps_the_lookup_it_was_trained_with() -> None:
    from emotive_core.model.inference import load_checkpoint
    from emotive_core.model.weights import default_checkpoint

    path = default_checkpoint()
    if path is None:
        pytest.skip("no embedded default checkpoint")
    net, meta = load_checkpoint(path)
    trained = meta["extra"]["train_config"]["model"]  # the config its training run wrote
    got = (net.cfg.temporal_offset, net.cfg.first_block)
    assert got == (trained["temporal_offset"], trained["first_block"])
    assert got == ("centres", "remap")  # the corrected lookup (docs/fidelity.md)


def test_default_sigma_is_the_papers_10_in_kymograph_bins() -> None:
    # sec. 4's sigma = 10, in bins (the 2,000-step ablation, docs/fidelity.md): one ON event at the
    # centre of bin 60 gives the column exp(-((c - 60) / 10)^2) over the bins c, cut at 3 sigma
    from emotive_core.events import make_events
    from emotive_core.representations import event_kymograph

    cfg = ModelConfig()
    assert cfg.kymo_sigma == 10.0
    t_us = round(60.5 * 100_000 / cfg.kymo_bins)  # 50417 us: 0.9996 of the event in bin 60
    ev = make_events(np.array([5]), np.array([3]), np.array([t_us]), np.array([1]))
    got = event_kymograph(ev, (8, 16), 0, 100_000, num_bins=cfg.kymo_bins, sigma_bins=cfg.kymo_sigma)
    c = np.arange(cfg.kymo_bins)
    want = np.where(np.abs(c - 60) <= 30, np.exp(-(((c - 60) / 10.0) ** 2)), 0.0)
    np.testing.assert_allclose(got.kx[:, 5], want, atol=2e-3)
    assert np.abs(got.kx[:, :5]).max() == 0.0 and np.abs(got.kx[:, 6:]).max() == 0.0
    np.testing.assert_allclose(got.ky[:, 3], want, atol=2e-3)
