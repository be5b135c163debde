"""Motion in depth vs the exact image trajectory of constant-velocity 3D points (pinhole camera)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline

from emotive_core.motion_in_depth import (
    MotionInDepthError,
    convert_motion_in_depth,
    fuse_motion_in_depth,
    fuse_views_to_one,
    fused_motion_in_depth,
    fusion_gains,
    motion_in_depth,
    motion_in_depth_from_values,
)
from emotive_core.nurbs import Trajectory, clamped_knot_vector

torch.set_num_threads(1)
F64 = torch.float64
FX, FY, CX, CY = 320.0, 290.0, 157.3, 121.9

# (X0, Y0, Z0) m, (Vx, Vy, Vz) m per window
POINTS = {
    "approach": ((1.0, -0.5, 10.0), (0.3, 0.2, -3.0)),
    "approach_near": ((-0.4, 0.3, 3.0), (-0.2, 0.1, -1.2)),
    "recede": ((0.8, 0.6, 5.0), (-0.5, 0.4, 2.5)),
    "recede_far": ((-2.0, 1.0, 40.0), (1.0, -0.5, 8.0)),
    "lateral": ((0.5, -1.0, 8.0), (1.5, -0.7, 0.0)),
}


def _pixel(p0: np.ndarray, v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Exact pixel positions `[T, 2]` of `p0 + v t` under the pinhole camera."""
    P = p0[None] + v[None] * t[:, None]
    return np.stack([FX * P[:, 0] / P[:, 2] + CX, FY * P[:, 1] / P[:, 2] + CY], axis=1)


def _pixel_velocity(p0: np.ndarray, v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Analytic d(pixel)/dt `[T, 2]`: `f (V_x Z - X V_z) / Z^2`."""
    P = p0[None] + v[None] * t[:, None]
    z = P[:, 2]
    return np.stack(
        [FX * (v[0] * z - P[:, 0] * v[2]) / z**2, FY * (v[1] * z - P[:, 1] * v[2]) / z**2], axis=1
    )


def _exact(name: str, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p0, v = (np.array(a, dtype=np.float64) for a in POINTS[name])
    disp = _pixel(p0, v, taus) - _pixel(p0, v, np.zeros(1))
    return disp, _pixel_velocity(p0, v, np.zeros(1)), _pixel_velocity(p0, v, taus)


def _true_mid(name: str, tau: float) -> float:
    p0, v = POINTS[name]
    return (p0[2] + v[2] * tau) / p0[2]


@pytest.mark.parametrize("name", list(POINTS))
@pytest.mark.parametrize("tau1", [0.5, 1.0])
def test_exact_trajectory_gives_depth_ratio(name: str, tau1: float) -> None:
    disp, v0, v1 = _exact(name, np.array([tau1]))
    m = motion_in_depth_from_values(torch.tensor(disp[0]), torch.tensor(v0[0]), torch.tensor(v1[0]), tau1)
    assert abs(float(m) - _true_mid(name, tau1)) < 1e-5
    # each axis alone (eq. mid of the supplementary) also gives Z1 / Z0 where it moves
    for axis in (0, 1):
        num = v0[0, axis] * tau1 + disp[0, axis]
        den = v1[0, axis] * tau1 + disp[0, axis]
        if abs(den) > 1e-3:
            assert abs(num / den - _true_mid(name, tau1)) < 1e-9


def test_batched_channel_first_layout() -> None:
    names = list(POINTS)
    vals = [_exact(n, np.array([1.0])) for n in names]
    disp = torch.tensor(np.stack([v[0][0] for v in vals], axis=-1))  # [2, P]
    v0 = torch.tensor(np.stack([v[1][0] for v in vals], axis=-1))
    v1 = torch.tensor(np.stack([v[2][0] for v in vals], axis=-1))
    m = motion_in_depth_from_values(disp[None], v0[None], v1[None], 1.0, dim=1)  # [1, 2, P] -> [1, P]
    ref = torch.tensor([_true_mid(n, 1.0) for n in names], dtype=F64)
    torch.testing.assert_close(m[0], ref, atol=1e-5, rtol=0)


def test_multi_view_fusion_of_exact_values() -> None:
    taus = [0.25, 0.5, 0.75, 1.0]
    for name in POINTS:
        disp, v0, vk = _exact(name, np.array(taus))
        mids = motion_in_depth_from_values(
            torch.tensor(disp), torch.tensor(v0), torch.tensor(vk), torch.tensor(taus, dtype=F64)
        )
        torch.testing.assert_close(
            mids, torch.tensor([_true_mid(name, t) for t in taus], dtype=F64), atol=1e-5, rtol=0
        )
        for tau_k in (1.0, 0.5):
            fused = fuse_motion_in_depth(mids, taus, tau_k)
            assert abs(float(fused) - _true_mid(name, tau_k)) < 1e-5
    # the multi-view relation by hand: M at 0.5 = 1.2 -> at 1.0 = 1.4
    assert float(convert_motion_in_depth(torch.tensor(1.2), 0.5, 1.0)) == pytest.approx(1.4)


def test_view_fusion_modes() -> None:
    taus = torch.tensor([1 / 6, 0.5, 1.0], dtype=F64)
    for name in POINTS:  # exact views (Z linear in tau): both modes give Z1/Z0
        disp, v0, vk = _exact(name, taus.numpy())
        mids = motion_in_depth_from_values(torch.tensor(disp), torch.tensor(v0), torch.tensor(vk), taus)
        for mode in ("mean", "lsq"):
            assert abs(float(fuse_views_to_one(mids, taus, mode)) - _true_mid(name, 1.0)) < 1e-5
    # by hand: M - 1 = 0.2 tau, plus an error of 0.05 on the shortest view
    mids = 1 + 0.2 * taus + torch.tensor([0.05, 0.0, 0.0], dtype=F64)
    mean = float(fuse_views_to_one(mids, taus, "mean"))
    lsq = float(fuse_views_to_one(mids, taus, "lsq"))
    assert mean == pytest.approx(1.2 + 0.05 * 6 / 3)  # the mean multiplies it by 1 / tau = 6, then / 3
    assert lsq == pytest.approx(1.2 + 0.05 * (1 / 6) / float((taus**2).sum()))
    assert abs(lsq - 1.2) < abs(mean - 1.2) / 10
    with pytest.raises(MotionInDepthError, match="fusion"):
        fuse_views_to_one(mids, taus, "median")


@pytest.mark.parametrize("mode", ["mean", "lsq"])
def test_fusion_gains_are_the_derivatives_of_the_fusion(mode: str) -> None:
    taus = torch.tensor([[1 / 6, 0.5, 2 / 3, 1.0], [1 / 3, 0.5, 5 / 6, 1.0]], dtype=F64)
    gen = torch.Generator().manual_seed(0)
    mids = (1 + 0.1 * torch.randn(2, 4, dtype=F64, generator=gen)).requires_grad_()
    fuse_views_to_one(mids, taus, mode).sum().backward()  # linear in the views: the gradient is the gain
    assert mids.grad is not None
    torch.testing.assert_close(fusion_gains(taus, mode), mids.grad)
    with pytest.raises(MotionInDepthError, match="fusion"):
        fusion_gains(taus, "median")


def _fit_trajectory(names: list[str]) -> Trajectory:
    """Least-squares cubic NURBS (5 control points, P_1 = 0, unit weights, uniform knots)."""
    degree, n_ctrl = 3, 5
    knots = np.array([0, 0, 0, 0, 0.5, 1, 1, 1, 1.0])
    ts = np.linspace(0, 1, 201)
    design = BSpline.design_matrix(ts, knots, degree).toarray()[:, 1:]  # drop P_1 (= 0)
    free = []
    for name in names:
        disp = _pixel(*(np.array(a) for a in POINTS[name]), ts) - _pixel(
            *(np.array(a) for a in POINTS[name]), ts[:1]
        )
        free.append(np.linalg.lstsq(design, disp, rcond=None)[0])
    k = clamped_knot_vector(torch.tensor([0.5], dtype=F64), degree).expand(len(names), -1)
    return Trajectory.from_free_points(
        torch.tensor(np.stack(free)), torch.ones(len(names), n_ctrl, dtype=F64), k, degree
    )


def test_nurbs_fit_gives_depth_ratio_within_tolerance() -> None:
    names = list(POINTS)
    traj = _fit_trajectory(names)
    for tau1 in (0.5, 1.0):
        m = motion_in_depth(traj, tau1)
        ref = torch.tensor([_true_mid(n, tau1) for n in names], dtype=F64)
        # fit error of a cubic to the rational pinhole motion (up to 40 % depth change):
        # |dM| < 1e-2 (measured max 4.3e-3); the lateral point stays exactly 1
        torch.testing.assert_close(m, ref, atol=1e-2, rtol=0)
        assert abs(float(m[names.index("lateral")]) - 1.0) < 1e-9
    fused = fused_motion_in_depth(traj, [0.25, 0.5, 0.75, 1.0], tau_k=1.0)
    ref1 = torch.tensor([_true_mid(n, 1.0) for n in names], dtype=F64)
    torch.testing.assert_close(fused, ref1, atol=1e-2, rtol=0)  # measured max 5.4e-3


def test_tiny_and_zero_motion() -> None:
    k = clamped_knot_vector(torch.tensor([0.5]), 3)
    zero = Trajectory.from_free_points(torch.zeros(4, 2), torch.ones(5), k, 3)
    assert float(motion_in_depth(zero)) == 1.0
    assert float(fused_motion_in_depth(zero, [0.5, 1.0])) == 1.0
    tiny = Trajectory.from_free_points(
        torch.tensor([[1e-5, 0], [3e-5, 1e-5], [2e-5, -1e-5], [4e-6, 2e-5]]), torch.ones(5), k, 3
    )
    m = motion_in_depth(tiny)
    assert torch.isfinite(m) and abs(float(m) - 1.0) < 1e-3
    # float32 zero velocity with non-zero displacement: finite
    m2 = motion_in_depth_from_values(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 2), 1.0)
    assert torch.equal(m2, torch.ones(3))


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: motion_in_depth_from_values(torch.zeros(3), torch.zeros(3), torch.zeros(3)), "2 \\(x, y\\)"),
        (lambda: motion_in_depth_from_values(torch.zeros(2), torch.zeros(2), torch.zeros(2), 0.0), "tau1"),
        (
            lambda: motion_in_depth_from_values(
                torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 2), torch.tensor([0.5, 1.0, 1.2])
            ),
            "tau1 must lie in \\(0, 1\\]; got values in \\[0.5, 1.2",
        ),
        (lambda: fuse_motion_in_depth(torch.ones(3), [0.5, 1.0]), "len\\(taus\\) = 2"),
        (lambda: fuse_motion_in_depth(torch.ones(2), [0.5, 1.5]), "taus"),
        (lambda: fuse_motion_in_depth(torch.ones(0), []), "at least one"),
    ],
)
def test_bad_input_raises(call, fragment: str) -> None:
    with pytest.raises(MotionInDepthError, match=fragment):
        call()
