"""NURBS trajectories vs independent references: scipy BSpline, geomdl, the rational formula."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from geomdl import NURBS
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline
from scipy.special import softmax
from torch import Tensor

from emotive_core.errors import EmotiveError
from emotive_core.nurbs import (
    NurbsError,
    Trajectory,
    basis_derivatives,
    basis_functions,
    clamped_knot_vector,
    density_knots_and_weights,
    fit_trajectory,
    nurbs_curve,
    nurbs_derivative,
    uniform_interior_knots,
    uniform_key_indices,
    uniform_knots_and_weights,
)

torch.set_num_threads(1)
F64 = torch.float64


def _knots(n_ctrl: int, degree: int, uniform: bool, rng: np.random.Generator) -> np.ndarray:
    n_int = n_ctrl - degree - 1
    interior = np.arange(1, n_int + 1) / (n_int + 1) if uniform else np.sort(rng.uniform(0.05, 0.95, n_int))
    return np.r_[np.zeros(degree + 1), interior, np.ones(degree + 1)]


def _taus(rng: np.random.Generator, knots: np.ndarray) -> np.ndarray:
    # exact ends, the interior knots themselves, and random points
    return np.unique(np.r_[0.0, 1.0, knots, rng.uniform(0, 1, 17)])


CASES = [(p, n, u) for p in (1, 2, 3, 4) for n in (p + 1, p + 3) for u in (True, False)]


@pytest.mark.parametrize(("degree", "n_ctrl", "uniform"), CASES)
def test_basis_and_derivative_match_scipy(degree: int, n_ctrl: int, uniform: bool) -> None:
    rng = np.random.default_rng(degree * 10 + n_ctrl)
    t = _knots(n_ctrl, degree, uniform, rng)
    x = _taus(rng, t)
    eye = BSpline(t, np.eye(n_ctrl), degree)
    ref_n = eye(x)
    ref_d = eye.derivative()(x)
    got_n = basis_functions(torch.tensor(x), torch.tensor(t), degree).numpy()
    got_d = basis_derivatives(torch.tensor(x), torch.tensor(t), degree).numpy()
    np.testing.assert_allclose(got_n, ref_n, atol=1e-12)
    np.testing.assert_allclose(got_d, ref_d, atol=1e-9)
    # design_matrix (a second scipy path) at the exact end points
    dm = BSpline.design_matrix(np.array([0.0, 1.0]), t, degree).toarray()
    np.testing.assert_allclose(got_n[[0, -1]], dm, atol=1e-12)
    assert got_n[-1, -1] == 1.0 and got_n[0, 0] == 1.0


def test_basis_element_single_function() -> None:
    t = np.array([0, 0, 0, 0, 0.2, 0.7, 1, 1, 1, 1.0])
    x = np.linspace(0, 1, 41)[1:-1]
    got = basis_functions(torch.tensor(x), torch.tensor(t), 3).numpy()
    for i in range(6):
        el = BSpline.basis_element(t[i : i + 5], extrapolate=False)
        ref = np.nan_to_num(el(x))
        np.testing.assert_allclose(got[:, i], ref, atol=1e-12)


@pytest.mark.parametrize(("degree", "n_ctrl", "uniform"), CASES)
def test_bspline_curve_and_derivative_match_scipy(degree: int, n_ctrl: int, uniform: bool) -> None:
    rng = np.random.default_rng(100 + degree * 10 + n_ctrl)
    t = _knots(n_ctrl, degree, uniform, rng)
    x = _taus(rng, t)
    c = rng.normal(0, 5, (n_ctrl, 2))
    spl = BSpline(t, c, degree)
    w = torch.ones(n_ctrl, dtype=F64)
    got = nurbs_curve(torch.tensor(c), w, torch.tensor(t), torch.tensor(x), degree).numpy()
    got_d = nurbs_derivative(torch.tensor(c), w, torch.tensor(t), torch.tensor(x), degree).numpy()
    np.testing.assert_allclose(got, spl(x), atol=1e-10)
    np.testing.assert_allclose(got_d, spl.derivative()(x), atol=1e-8)


def _geomdl_curve(pts: np.ndarray, w: np.ndarray, t: np.ndarray, degree: int) -> NURBS.Curve:
    crv = NURBS.Curve()
    crv.degree = degree
    crv.ctrlptsw = [[*(p * wi), wi] for p, wi in zip(pts, w, strict=True)]
    crv.knotvector = t.tolist()
    return crv


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_nurbs_matches_geomdl_and_rational_formula(degree: int) -> None:
    rng = np.random.default_rng(7 + degree)
    n_ctrl = degree + 3
    t = _knots(n_ctrl, degree, False, rng)
    pts = rng.normal(0, 3, (n_ctrl, 2))
    w = rng.uniform(0.2, 3.0, n_ctrl)
    x = _taus(rng, t)
    args = (torch.tensor(pts), torch.tensor(w), torch.tensor(t), torch.tensor(x), degree)
    got, got_d = nurbs_curve(*args).numpy(), nurbs_derivative(*args).numpy()
    crv = _geomdl_curve(pts, w, t, degree)
    ref = np.array([crv.derivatives(float(u), order=1) for u in x])  # [T, 2 (C, C'), 2]
    np.testing.assert_allclose(got, ref[:, 0], atol=1e-9)
    np.testing.assert_allclose(got_d, ref[:, 1], atol=1e-7)
    # homogeneous coordinates through scipy: C = A / W, C' = (A' - C W') / W
    a_spl, w_spl = BSpline(t, pts * w[:, None], degree), BSpline(t, w, degree)
    c = a_spl(x) / w_spl(x)[:, None]
    dc = (a_spl.derivative()(x) - c * w_spl.derivative()(x)[:, None]) / w_spl(x)[:, None]
    np.testing.assert_allclose(got, c, atol=1e-10)
    np.testing.assert_allclose(got_d, dc, atol=1e-8)


def test_derivative_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    t = _knots(6, 3, False, rng)
    traj = Trajectory(
        torch.tensor(rng.normal(0, 4, (4, 6, 2))),
        torch.tensor(rng.uniform(0.3, 2, (4, 6))),
        torch.tensor(t).expand(4, -1),
        3,
    )
    x = torch.tensor([0.13, 0.5, 0.77], dtype=F64)
    h = 1e-6
    fd = (traj.at(x + h) - traj.at(x - h)) / (2 * h)  # central, O(h^2)
    torch.testing.assert_close(traj.velocity(x), fd, atol=1e-5, rtol=1e-5)
    # second-order one-sided stencils at tau = 0 and tau = 1
    f = traj.at(torch.tensor([0.0, h, 2 * h, 1 - 2 * h, 1 - h, 1.0], dtype=F64))
    fd0 = (-3 * f[..., 0, :] + 4 * f[..., 1, :] - f[..., 2, :]) / (2 * h)
    fd1 = (3 * f[..., 5, :] - 4 * f[..., 4, :] + f[..., 3, :]) / (2 * h)
    torch.testing.assert_close(traj.velocity(0.0), fd0, atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(traj.velocity(1.0), fd1, atol=1e-4, rtol=1e-5)


def test_gradcheck_wrt_control_points_and_weights() -> None:
    rng = np.random.default_rng(5)
    t = torch.tensor(_knots(5, 3, False, rng))
    w = torch.tensor(rng.uniform(0.5, 2, 5), requires_grad=True)
    ctrl = torch.tensor(rng.normal(0, 2, (3, 5, 2)), requires_grad=True)
    x = torch.tensor([0.0, 0.3, 0.6, 1.0], dtype=F64)
    assert torch.autograd.gradcheck(lambda c, ww: nurbs_curve(c, ww, t, x, 3), (ctrl, w))
    assert torch.autograd.gradcheck(lambda c, ww: nurbs_derivative(c, ww, t, x, 3), (ctrl, w))


@pytest.mark.parametrize(
    "interior",
    [[0.5, 0.5], [0.4, 0.4, 0.4], [0.2, 0.2, 0.7], [0.999, 0.999], [1e-3, 1e-3, 1e-3]],
)
def test_repeated_knots_no_nan_and_match_scipy(interior: list[float]) -> None:
    degree = 3
    t = np.r_[np.zeros(4), interior, np.ones(4)]
    n_ctrl = len(t) - degree - 1
    rng = np.random.default_rng(11)
    c = rng.normal(0, 2, (n_ctrl, 2))
    x = np.unique(np.r_[0.0, 1.0, interior, np.linspace(0, 1, 23)])
    knots = torch.tensor(t, requires_grad=True)
    ctrl = torch.tensor(c, requires_grad=True)
    w = torch.ones(n_ctrl, dtype=F64, requires_grad=True)
    val = nurbs_curve(ctrl, w, knots, torch.tensor(x), degree)
    vel = nurbs_derivative(ctrl, w, knots, torch.tensor(x), degree)
    (val.sum() + vel.sum()).backward()
    for g in (ctrl.grad, w.grad, knots.grad):
        assert g is not None and torch.isfinite(g).all()
    spl = BSpline(t, c, degree)
    np.testing.assert_allclose(val.detach().numpy(), spl(x), atol=1e-10)
    np.testing.assert_allclose(vel.detach().numpy(), spl.derivative()(x), atol=1e-7)


@pytest.mark.parametrize("interior", [[0.0, 0.6], [0.3, 1.0], [1.0, 1.0]])
def test_end_knot_multiplicity_above_clamp_stays_finite(interior: list[float]) -> None:
    # interior knots at 0 or 1 (multiplicity > p + 1 at an end): a zero basis function, no NaN
    t = np.r_[np.zeros(4), interior, np.ones(4)]
    n_ctrl = len(t) - 4
    c = np.random.default_rng(2).normal(0, 2, (n_ctrl, 2))
    knots = torch.tensor(t, requires_grad=True)
    ctrl = torch.tensor(c, requires_grad=True)
    w = torch.ones(n_ctrl, dtype=F64, requires_grad=True)
    x = torch.linspace(0, 1, 21, dtype=F64)
    val = nurbs_curve(ctrl, w, knots, x, 3)
    vel = nurbs_derivative(ctrl, w, knots, x, 3)
    (val.sum() + vel.sum()).backward()
    assert all(torch.isfinite(g).all() for g in (val, vel, ctrl.grad, w.grad, knots.grad))
    torch.testing.assert_close(basis_functions(x, knots.detach(), 3).sum(-1), torch.ones_like(x))
    # inside the domain and as the left limit at tau = 1 it is the scipy spline
    xs = np.r_[x.numpy()[:-1], 1 - 1e-12]
    np.testing.assert_allclose(val.detach().numpy(), BSpline(t, c, 3)(xs), atol=1e-9)


def test_batched_per_pixel_knots_and_broadcast_tau() -> None:
    rng = np.random.default_rng(13)
    h, w_, n, p = 2, 3, 5, 3
    knots = np.stack([_knots(n, p, False, rng) for _ in range(h * w_)]).reshape(h, w_, -1)
    ctrl = rng.normal(0, 1, (h, w_, n, 2))
    wts = rng.uniform(0.5, 2, (h, w_, n))
    x = np.array([0.0, 0.25, 1.0])
    got = nurbs_curve(torch.tensor(ctrl), torch.tensor(wts), torch.tensor(knots), torch.tensor(x), p)
    assert got.shape == (h, w_, 3, 2)
    for i in range(h):
        for j in range(w_):
            ref = _geomdl_curve(ctrl[i, j], wts[i, j], knots[i, j], p).evaluate_list(x.tolist())
            np.testing.assert_allclose(got[i, j].numpy(), np.array(ref), atol=1e-10)


def test_float32_supported() -> None:
    t = clamped_knot_vector(torch.tensor([0.4]), 3)
    ctrl = torch.randn(5, 2)
    out = nurbs_curve(ctrl, torch.ones(5), t, torch.tensor([0.0, 1.0]), 3)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out[1], ctrl[-1])


# ---- hypothesis: NURBS invariants ------------------------------------------------------------


@st.composite
def nurbs_inputs(draw: st.DrawFn) -> tuple[Tensor, Tensor, Tensor, Tensor, int]:
    degree = draw(st.integers(1, 4))
    n_ctrl = draw(st.integers(degree + 1, degree + 4))
    n_int = n_ctrl - degree - 1
    interior = sorted(draw(st.lists(st.floats(1e-3, 1 - 1e-3), min_size=n_int, max_size=n_int)))
    ctrl = draw(st.lists(st.floats(-100, 100), min_size=2 * n_ctrl, max_size=2 * n_ctrl))
    w = draw(st.lists(st.floats(0.05, 20.0), min_size=n_ctrl, max_size=n_ctrl))
    tau = draw(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6))
    knots = clamped_knot_vector(torch.tensor(interior, dtype=F64), degree)
    return (
        torch.tensor(ctrl, dtype=F64).reshape(n_ctrl, 2),
        torch.tensor(w, dtype=F64),
        knots,
        torch.tensor(tau, dtype=F64),
        degree,
    )


@settings(max_examples=60, deadline=None)
@given(nurbs_inputs())
def test_basis_partition_of_unity_and_non_negative(inp: tuple) -> None:
    _, _, knots, tau, degree = inp
    n = basis_functions(tau, knots, degree)
    assert (n >= -1e-15).all()
    torch.testing.assert_close(n.sum(-1), torch.ones_like(tau), atol=1e-12, rtol=0)
    assert torch.isfinite(basis_derivatives(tau, knots, degree)).all()


@settings(max_examples=60, deadline=None)
@given(nurbs_inputs())
def test_endpoint_interpolation(inp: tuple) -> None:
    ctrl, w, knots, _, degree = inp
    ends = nurbs_curve(ctrl, w, knots, torch.tensor([0.0, 1.0], dtype=F64), degree)
    torch.testing.assert_close(ends[0], ctrl[0], atol=1e-9, rtol=1e-12)
    torch.testing.assert_close(ends[1], ctrl[-1], atol=1e-9, rtol=1e-12)
    traj = Trajectory.from_free_points(ctrl[1:], w, knots, degree)
    torch.testing.assert_close(traj.at(0.0), torch.zeros(2, dtype=F64), atol=1e-12, rtol=0)
    torch.testing.assert_close(traj.at(1.0), ctrl[-1], atol=1e-9, rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    nurbs_inputs(),
    st.lists(st.floats(-3, 3), min_size=4, max_size=4),
    st.lists(st.floats(-50, 50), min_size=2, max_size=2),
)
def test_affine_invariance(inp: tuple, a: list[float], b: list[float]) -> None:
    ctrl, w, knots, tau, degree = inp
    A = torch.tensor(a, dtype=F64).reshape(2, 2)
    bb = torch.tensor(b, dtype=F64)
    lhs = nurbs_curve(ctrl, w, knots, tau, degree) @ A.T + bb
    rhs = nurbs_curve(ctrl @ A.T + bb, w, knots, tau, degree)
    torch.testing.assert_close(lhs, rhs, atol=1e-8, rtol=1e-9)
    # velocity transforms linearly (translation drops out)
    dl = nurbs_derivative(ctrl, w, knots, tau, degree) @ A.T
    dr = nurbs_derivative(ctrl @ A.T + bb, w, knots, tau, degree)
    torch.testing.assert_close(dl, dr, atol=1e-6, rtol=1e-7)


@settings(max_examples=30, deadline=None)
@given(nurbs_inputs(), st.floats(0.01, 100.0))
def test_common_weight_scale_invariance(inp: tuple, s: float) -> None:
    ctrl, w, knots, tau, degree = inp
    torch.testing.assert_close(
        nurbs_curve(ctrl, w, knots, tau, degree),
        nurbs_curve(ctrl, w * s, knots, tau, degree),
        atol=1e-9,
        rtol=1e-9,
    )


# ---- knots and weights from density ----------------------------------------------------------


def test_density_knots_weights_hand_case() -> None:
    # N_a = 6; top-5 are sub-blocks 6, 2, 4, 1, 5 (densities 9, 8, 7, 6, 5); sub-block 3 dropped
    d = torch.tensor([6.0, 8.0, 1.0, 7.0, 5.0, 9.0], dtype=F64)
    knots, w, key = density_knots_and_weights(d, n_ctrl=5, degree=3)
    torch.testing.assert_close(key, torch.tensor([1, 2, 4, 5, 6], dtype=F64) / 6)
    # one interior knot = mean of key times 2..4 (0-based 1..3) = (2 + 4 + 5) / 18
    torch.testing.assert_close(knots, torch.tensor([0, 0, 0, 0, 11 / 18, 1, 1, 1, 1], dtype=F64))
    torch.testing.assert_close(w, torch.tensor(softmax([6.0, 8.0, 7.0, 5.0, 9.0])))


def test_density_more_interior_knots_and_batch() -> None:
    d = torch.tensor([[0, 3, 1, 4, 1, 5, 9, 2], [8, 7, 6, 5, 4, 3, 2, 1]], dtype=F64)
    knots, w, key = density_knots_and_weights(d, n_ctrl=6, degree=2)
    # row 0: top-6 = sub-blocks 7, 6, 4, 2, 8 and 3 (blocks 3 and 5 tie at 1: the earlier one is kept)
    torch.testing.assert_close(key[0], torch.tensor([2, 3, 4, 6, 7, 8], dtype=F64) / 8)
    torch.testing.assert_close(key[1], torch.tensor([1, 2, 3, 4, 5, 6], dtype=F64) / 8)
    # interior j = 1..3 (0-based windows of 2 starting at 1): (3+4)/16, (4+6)/16, (6+7)/16
    torch.testing.assert_close(knots[0, 3:6], torch.tensor([7 / 16, 10 / 16, 13 / 16], dtype=F64))
    assert knots.shape == (2, 9) and w.shape == (2, 6)
    torch.testing.assert_close(w[1], torch.tensor(softmax([8.0, 7, 6, 5, 4, 3])))


def test_density_all_zero_and_huge_stay_finite_deterministic() -> None:
    zero = torch.zeros(3, 6)
    knots, w, key = density_knots_and_weights(zero)
    torch.testing.assert_close(key, (torch.arange(1, 6) / 6).expand(3, 5))
    torch.testing.assert_close(w, torch.full((3, 5), 0.2))
    huge = torch.tensor([[1e4, 0, 0, 0, 0, 0]])
    knots_h, w_h, _ = density_knots_and_weights(huge)
    assert (w_h > 0).all() and torch.isfinite(w_h).all()
    ctrl = torch.randn(1, 5, 2)
    out = nurbs_curve(ctrl, w_h, knots_h, torch.linspace(0, 1, 11), 3)
    assert torch.isfinite(out).all()
    again = density_knots_and_weights(huge)
    assert all(torch.equal(a, b) for a, b in zip((knots_h, w_h), again[:2], strict=True))


def test_density_no_gradient() -> None:
    d = torch.rand(2, 6, requires_grad=True)
    knots, w, key = density_knots_and_weights(d)
    assert not knots.requires_grad and not w.requires_grad and not key.requires_grad


def test_uniform_variant() -> None:
    knots, w, key = uniform_knots_and_weights((2, 3), n_ctrl=5, degree=3, n_a=6, dtype=F64)
    torch.testing.assert_close(knots[1, 2], torch.tensor([0, 0, 0, 0, 0.5, 1, 1, 1, 1], dtype=F64))
    assert torch.equal(w, torch.ones(2, 3, 5, dtype=F64))
    torch.testing.assert_close(key[0, 0], torch.tensor([2, 3, 4, 5, 6], dtype=F64) / 6)
    assert uniform_key_indices(3, 6) == [2, 4, 6]
    torch.testing.assert_close(uniform_interior_knots(6, 2), torch.tensor([0.25, 0.5, 0.75]))


def test_trajectory_shapes() -> None:
    knots, w, _ = uniform_knots_and_weights((4, 3))
    free = torch.randn(4, 3, 4, 2)
    traj = Trajectory.from_free_points(free, w, knots, 3)
    assert traj.n_ctrl == 5
    assert traj.at(0.5).shape == (4, 3, 2)
    assert traj.at(torch.tensor([0.0, 0.5, 1.0])).shape == (4, 3, 3, 2)
    assert traj.velocity(torch.rand(4, 3, 7)).shape == (4, 3, 7, 2)
    torch.testing.assert_close(traj.at(1.0), free[..., -1, :])


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: basis_functions(torch.tensor([1.5]), clamped_knot_vector(torch.tensor([0.5]), 3), 3), "tau"),
        (lambda: basis_functions(torch.tensor([0.5]), torch.tensor([0.0, 0, 1, 1]), 3), "knots has 4"),
        (
            lambda: basis_functions(torch.tensor([0.5]), torch.tensor([0.0, 0, 0.7, 0.2, 1, 1]), 1),
            "non-decreasing",
        ),
        (
            lambda: nurbs_curve(
                torch.zeros(4, 2), torch.ones(5), clamped_knot_vector(torch.tensor([0.5]), 3), 0.5, 3
            ),
            "ctrl",
        ),
        (
            lambda: nurbs_curve(
                torch.zeros(5, 2), torch.zeros(5), clamped_knot_vector(torch.tensor([0.5]), 3), 0.5, 3
            ),
            "weights",
        ),
        (lambda: density_knots_and_weights(torch.rand(4), n_ctrl=5), "n_ctrl"),
        (lambda: density_knots_and_weights(torch.tensor([1.0, float("nan"), 0, 0, 0, 0])), "NaN"),
        (lambda: basis_functions(torch.tensor([0.5]), torch.tensor([0.0, 0, 1, 1]), -1), "degree"),
    ],
)
def test_bad_input_raises_typed_error(call, fragment: str) -> None:
    with pytest.raises(NurbsError, match=fragment) as info:
        call()
    assert isinstance(info.value, EmotiveError) and isinstance(info.value, ValueError)


def test_fit_trajectory_recovers_a_nurbs_exactly() -> None:
    g = torch.Generator().manual_seed(5)
    knots, _, _ = uniform_knots_and_weights((4,), 5, 3, dtype=torch.float64)
    weights = 0.5 + torch.rand(4, 5, generator=g, dtype=torch.float64)
    free = torch.randn(4, 4, 2, generator=g, dtype=torch.float64) * 10
    truth = Trajectory.from_free_points(free, weights, knots, 3)
    taus = torch.linspace(0, 1, 17, dtype=torch.float64)
    fit = fit_trajectory(truth.at(taus), taus, weights, knots, 3)
    torch.testing.assert_close(fit.control_points[..., 1:, :], free)
    with pytest.raises(NurbsError, match="samples"):
        fit_trajectory(truth.at(taus[:3]), taus[:3], weights, knots, 3)


def _pinhole_curve(taus: Tensor, m: float) -> Tensor:
    """Image displacement of a point with constant 3D velocity, f = 100 px, Z(1)/Z(0) = m: [T, 2]."""
    x0, y0, z0 = 2.0, -1.0, 10.0
    vx, vy, vz = 3.0, 0.5, (m - 1.0) * z0
    z = z0 + vz * taus
    u = 100 * (x0 + vx * taus) / z - 100 * x0 / z0
    v = 100 * (y0 + vy * taus) / z - 100 * y0 / z0
    return torch.stack([u, v], -1)


def test_non_unit_weights_cost_the_motion_in_depth_of_a_fitted_curve() -> None:
    # A clamped B-spline has linear precision; a NURBS with unequal weights does not, and M is a ratio
    # of derivatives: the least-squares fit of an exact pinhole curve keeps M with unit weights only.
    from emotive_core.motion_in_depth import motion_in_depth

    taus = torch.linspace(0, 1, 41, dtype=torch.float64)
    knots, unit, _ = uniform_knots_and_weights((), 5, 3, dtype=torch.float64)
    for m in (0.8, 1.1, 1.3):
        pts = _pinhole_curve(taus, m)
        err = {}
        for name, w in {"unit": unit, "e": torch.tensor([1, np.e, 1, np.e, 1], dtype=torch.float64),
                        "e^(1/16)": torch.tensor([1, np.e ** (1 / 16), 1, np.e ** (1 / 16), 1],
                                                 dtype=torch.float64)}.items():
            fit = fit_trajectory(pts, taus, w, knots, 3)
            err[name] = abs(float(torch.log(motion_in_depth(fit, 1.0))) - np.log(m))
        assert err["unit"] < 0.01 * abs(np.log(m)) + 1e-4
        assert err["e"] > 10 * err["unit"] and err["e"] > 0.05
        assert err["e^(1/16)"] < err["e"] / 8
