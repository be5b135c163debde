"""Section 3.5 losses against hand-computed values and scipy B-splines."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline

from emotive_core.model.emotive import EmotiveOutput
from emotive_core.model.losses import LossInputError, emotive_loss, motion_weight, temporal_gradient_loss

KNOTS = np.array([0, 0, 0, 0, 0.5, 1, 1, 1, 1.0])
GREVILLE = np.array([0, 1 / 6, 0.5, 5 / 6, 1.0])  # linear precision: P_i = v xi_i gives T(tau) = v tau


def make_output(ctrl: np.ndarray, mid: np.ndarray | None = None) -> EmotiveOutput:
    """ctrl [B, 5, 2, H, W] with the uniform cubic knot vector and unit weights."""
    c = torch.as_tensor(ctrl, dtype=torch.float64)
    b, n, _, h, w = c.shape
    knots = torch.as_tensor(KNOTS).view(1, -1, 1, 1).expand(b, -1, h, w).contiguous()
    weights = torch.ones(b, n, h, w, dtype=torch.float64)
    keys = torch.linspace(0.2, 1, n, dtype=torch.float64).view(1, n, 1, 1).expand(b, n, h, w)
    m = torch.ones(b, 1, h, w, dtype=torch.float64) if mid is None else torch.as_tensor(mid)
    return EmotiveOutput(c, knots, weights, keys, c[:, -1], m, 3)


def linear_ctrl(v: np.ndarray, b: int = 1, h: int = 3, w: int = 4) -> np.ndarray:
    """Control points of T(tau) = v tau for velocity v [2] px per window."""
    ctrl = GREVILLE[:, None] * np.asarray(v, float)[None, :]
    return np.broadcast_to(ctrl[None, :, :, None, None], (b, 5, 2, h, w)).copy()


def test_sequence_weights_and_valid_mask() -> None:
    b, h, w = 2, 3, 4
    gt = np.zeros((b, 2, h, w))
    gt[:, 0] = 3.0
    valid = np.ones((b, h, w), bool)
    valid[:, 0, 0] = False
    outs = []
    errs = [2.0, 1.0, 0.5]  # per-iteration error in x (y error 0)
    for e in errs:
        ctrl = linear_ctrl([3.0 + e, 0.0], b, h, w)
        ctrl[:, :, :, 0, 0] = 1e6  # invalid pixel: must not count
        outs.append(make_output(ctrl))
    gt_mid = np.full((b, 1, h, w), 0.9)
    total, parts = emotive_loss(
        outs,
        torch.as_tensor(gt),
        torch.as_tensor(valid),
        torch.as_tensor(gt_mid),
        torch.as_tensor(valid),
        lambda_t=0.0,
    )
    expect_flow = sum(0.8 ** (3 - k) * e for k, e in enumerate(errs, start=1))
    expect_mid = sum(0.8 ** (3 - k) * 0.1 for k in range(1, 4))
    assert float(parts["flow"]) == pytest.approx(expect_flow, rel=1e-12)
    assert float(parts["mid"]) == pytest.approx(expect_mid, rel=1e-9)
    assert float(total) == pytest.approx(expect_flow + expect_mid, rel=1e-9)
    assert float(parts["epe"]) == pytest.approx(0.5, rel=1e-12)
    t_valid = torch.as_tensor(valid)
    args = (outs, torch.as_tensor(gt), t_valid, torch.as_tensor(gt_mid), t_valid)
    total20, parts20 = emotive_loss(*args, lambda_t=0.0, mid_weight=20.0)
    assert float(parts20["mid"]) == pytest.approx(expect_mid, rel=1e-9)  # the part is reported unweighted
    assert float(total20) == pytest.approx(expect_flow + 20.0 * expect_mid, rel=1e-9)
    with pytest.raises(LossInputError, match="mid_weight"):
        emotive_loss(*args, mid_weight=-1.0)


def test_temporal_gradient_is_zero_for_linear_motion_and_matches_scipy() -> None:
    lin = make_output(linear_ctrl([4.0, -2.0]))
    assert float(temporal_gradient_loss(lin)) == pytest.approx(0.0, abs=1e-9)
    rng = np.random.default_rng(0)
    ctrl = rng.normal(size=(2, 5, 2, 3, 4)) * 3
    ctrl[:, 0] = 0
    out = make_output(ctrl)
    taus = np.linspace(0, 1, 11)
    total = 0.0
    for bi in range(2):
        for y in range(3):
            for x in range(4):
                vel = BSpline(KNOTS, ctrl[bi, :, :, y, x], 3).derivative()(taus)  # [11, 2]
                total += np.abs(np.diff(vel, axis=0)).sum()
    assert float(temporal_gradient_loss(out)) == pytest.approx(total / 2, rel=1e-9)  # sum, mean over batch
    assert float(temporal_gradient_loss(out, reduction="mean")) == pytest.approx(total / 24, rel=1e-9)
    _, parts = emotive_loss([out], out.flow.detach(), lambda_t=1e-7)
    assert float(parts["temporal"]) == pytest.approx(total / 2, rel=1e-9)


def test_multi_timestamp_supervision() -> None:
    v = np.array([6.0, 2.0])
    out = make_output(linear_ctrl(v))
    gt1 = torch.as_tensor(np.broadcast_to(v[None, :, None, None], (1, 2, 3, 4)).copy())
    half = gt1 * 0.5
    _, parts = emotive_loss([out], gt1, flow_taus={0.5: (half, None)}, lambda_t=0.0)
    assert float(parts["flow_taus"]) == pytest.approx(0.0, abs=1e-12)
    _, parts = emotive_loss([out, out], gt1, flow_taus={0.5: (half + 1.0, None)}, lambda_t=0.0)
    assert float(parts["flow_taus"]) == pytest.approx((0.8 + 1.0) * 2.0, rel=1e-12)  # |1| + |1| per pixel


def test_gradient_flows_and_errors() -> None:
    ctrl = torch.tensor(linear_ctrl([1.0, 1.0]), requires_grad=True)
    out = make_output(ctrl.detach().numpy())
    out.control_points = ctrl
    out.flow = ctrl[:, -1]
    total, _ = emotive_loss([out], torch.zeros(1, 2, 3, 4, dtype=torch.float64), lambda_t=1e-7)
    total.backward()
    assert ctrl.grad is not None and torch.isfinite(ctrl.grad).all() and ctrl.grad.abs().sum() > 0
    with pytest.raises(LossInputError, match="flow_gt"):
        emotive_loss([out], torch.zeros(1, 2, 3, 5))
    with pytest.raises(LossInputError, match="empty"):
        emotive_loss([], torch.zeros(1, 2, 3, 4))
    with pytest.raises(LossInputError, match="flow_valid"):
        emotive_loss([out], torch.zeros(1, 2, 3, 4, dtype=torch.float64), torch.ones(1, 3, 3))


def test_view_consistency_loss() -> None:
    v = np.array([4.0, -2.0])
    out = make_output(linear_ctrl(v, h=2, w=3), mid=np.full((1, 1, 2, 3), 1.2))
    gt_flow = torch.from_numpy(np.broadcast_to(v.reshape(1, 2, 1, 1), (1, 2, 2, 3)).copy())
    mid_gt = torch.full((1, 1, 2, 3), 1.2, dtype=torch.float64)
    keys = out.key_times  # [1, 5, 2, 3]
    exact = dataclasses.replace(out, mid_views=mid_gt.expand_as(keys).clone())
    _, parts = emotive_loss([exact], gt_flow, mid_gt=mid_gt, view_weight=1.0, lambda_t=0.0)
    assert float(parts["views"]) == 0.0
    off = exact.mid_views.clone()
    off[:, 0] += 0.5  # the first view (key time keys[:, 0]) reads M 0.5 too high at tau = 1
    wrong = dataclasses.replace(out, mid_views=off)
    total0, _ = emotive_loss([wrong], gt_flow, mid_gt=mid_gt, lambda_t=0.0)
    total, parts = emotive_loss([wrong], gt_flow, mid_gt=mid_gt, view_weight=2.0, lambda_t=0.0)
    expect = float((keys[:, 0] * 0.5).mean()) / keys.shape[1]  # tau_j |error| averaged over the views
    assert float(parts["views"]) == pytest.approx(expect)
    assert float(total - total0) == pytest.approx(2.0 * expect)
    # an output without views (spatial variant, eval mode) adds nothing
    _, parts = emotive_loss([out], gt_flow, mid_gt=mid_gt, view_weight=1.0, lambda_t=0.0)
    assert float(parts["views"]) == 0.0
    with pytest.raises(LossInputError, match="view_weight"):
        emotive_loss([exact], gt_flow, mid_gt=mid_gt, view_weight=-1.0)


def test_motion_weight_by_hand_and_in_the_loss() -> None:
    motion = torch.tensor([0.5, 4.0], dtype=torch.float64, requires_grad=True)
    w = motion_weight(motion, 2.0)
    torch.testing.assert_close(w, torch.tensor([0.25, 1.0], dtype=torch.float64))
    assert not w.requires_grad
    # in the loss: pixel (0, 0) barely moves, pixel (0, 1) moves 8 px; both read M 0.3 too high
    v = np.array([4.0, 0.0])
    out = make_output(linear_ctrl(v, h=1, w=2), mid=np.full((1, 1, 1, 2), 1.3))
    n = out.key_times.shape[1]
    sc = torch.full((1, n, 1, 2), 8.0, dtype=torch.float64)
    sc[..., 0] = 0.01
    fused_motion = torch.tensor([0.02, 5.0], dtype=torch.float64).view(1, 1, 1, 2)
    out = dataclasses.replace(out, mid_scale=sc, mid_motion=fused_motion,
                              mid_views=torch.full((1, n, 1, 2), 1.3, dtype=torch.float64))
    gt_flow = torch.from_numpy(np.broadcast_to(v.reshape(1, 2, 1, 1), (1, 2, 1, 2)).copy())
    mid_gt = torch.ones(1, 1, 1, 2, dtype=torch.float64)
    _, plain = emotive_loss([out], gt_flow, mid_gt=mid_gt, view_weight=1.0, lambda_t=0.0)
    _, capped = emotive_loss([out], gt_flow, mid_gt=mid_gt, view_weight=1.0, lambda_t=0.0, mid_min_motion=1.0)
    assert float(plain["mid"]) == pytest.approx(0.3)
    assert float(capped["mid"]) == pytest.approx(0.3 * (0.02 + 1.0) / 2)
    views_still = float((out.key_times[0, :, 0, 0] * 0.3 * 0.01).mean())
    views_moving = float((out.key_times[0, :, 0, 1] * 0.3).mean())
    assert float(capped["views"]) == pytest.approx((views_still + views_moving) / 2)
    with pytest.raises(LossInputError, match="mid_min_motion"):
        emotive_loss([out], gt_flow, mid_gt=mid_gt, mid_min_motion=-1.0)


def test_motion_weight_bounds_the_gradient_of_a_still_pixel() -> None:
    """Algorithm 1 on a pinhole trajectory shrunk by s: the plain |M - M_gt| gradient grows as 1/s, the
    weighted one stays bounded (section 3.5 has no weighting; this is the mid_min_motion option)."""
    from emotive_core.model.emotive import mid_views_and_scale
    from emotive_core.nurbs import Trajectory

    taus = np.linspace(0, 1, 21)
    x = 40.0 * (1 / (1 - 0.3 * taus) - 1)  # x0 = 40 px from the principal point, approaching: Z1/Z0 = 0.7
    keys = torch.tensor([[0.5, 1.0]], dtype=torch.float64)
    grads = {}
    for s in (1.0, 1e-3, 1e-5):
        pts = torch.tensor(np.stack([x, 0.5 * x], -1) * s, dtype=torch.float64)
        cp = torch.zeros(5, 2, dtype=torch.float64)
        basis = torch.as_tensor(BSpline.design_matrix(taus, KNOTS, 3).toarray())  # scipy: the B-spline basis
        cp[1:] = torch.linalg.lstsq(basis[:, 1:], pts).solution  # P_1 = 0
        for c in (0.0, 1.0):
            ctrl = cp.clone().requires_grad_(True)
            traj = Trajectory(ctrl.unsqueeze(0), torch.ones(1, 5, dtype=torch.float64),
                              torch.as_tensor(KNOTS).unsqueeze(0), 3)
            mids, scale = mid_views_and_scale(traj, keys, 1e-12)
            assert not scale.requires_grad
            with torch.no_grad():  # |b_j| = |T'(tau_j) tau_j + T(tau_j)| against finite differences
                h = 1e-6
                for j, t in enumerate((0.5, 1.0)):
                    vel = (traj.at(t) - traj.at(t - h)) / h
                    ref = (vel * t + traj.at(t)).norm()
                    assert float(scale[0, j]) == pytest.approx(float(ref), rel=1e-4)
            err = (mids - (1 - 0.3 * keys)).abs()  # view j's truth Z(tau_j) / Z(0)
            if c > 0:
                err = err * motion_weight(scale, c)
            err.sum().backward()
            grads[(s, c)] = float(ctrl.grad.norm())
    assert grads[(1e-3, 0.0)] == pytest.approx(1e3 * grads[(1.0, 0.0)], rel=0.01)  # plain: grows as 1 / s
    assert grads[(1e-5, 0.0)] == pytest.approx(1e5 * grads[(1.0, 0.0)], rel=0.01)
    assert grads[(1.0, 1.0)] == grads[(1.0, 0.0)]  # |b| >> c px: weight 1, unchanged
    assert grads[(1e-3, 1.0)] < 0.05 * grads[(1e-3, 0.0)]
    assert grads[(1e-5, 1.0)] == pytest.approx(grads[(1e-3, 1.0)], rel=0.05)  # weighted: a bound, ~1/c
