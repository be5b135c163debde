"""Batched NURBS trajectories in torch (paper section 3.3, supplementary eqs.).

Every function is batched over arbitrary leading "pixel" dims `...`, works in float32 or
float64 and is differentiable w.r.t. control points (and NaN-free w.r.t. knots and weights).
Trajectory time `tau` is dimensionless in `[0, 1]` over one window; control points and curve
values are displacements in pixels.

Conventions:
- Knot vectors are clamped: `p + 1` zeros, `n_ctrl - p - 1` interior knots, `p + 1` ones,
  so `m = n_ctrl + p + 1`.
- Cox-de Boor with half-open spans `[t_i, t_{i+1})`; at the right end of the domain the last
  non-empty span is used, so `tau = 1` is exact (left limit). Every `0/0` term is `0`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from emotive_core.errors import EmotiveError

#: Interior knots are kept in `(KNOT_EPS, 1 - KNOT_EPS)` (docs/design-choices.md, density adaptation).
KNOT_EPS = 1e-3
#: Floor of a softmax weight before renormalisation: keeps the rational denominator > 0 in
#: float32 when densities are large (softmax of counts underflows to exactly 0 otherwise).
MIN_WEIGHT = 1e-6


class NurbsError(EmotiveError):
    """Bad NURBS input: degree, knot vector, weights, shapes or parameter range."""


def _check_degree(degree: int) -> None:
    if not isinstance(degree, int) or isinstance(degree, bool) or degree < 0:
        raise NurbsError(f"degree must be an int >= 0, got {degree!r}")


def _check_float(name: str, x: Tensor) -> None:
    if not isinstance(x, Tensor):
        raise NurbsError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dtype not in (torch.float32, torch.float64):
        raise NurbsError(f"{name} must be float32 or float64, got {x.dtype}")


def _check_knots(knots: Tensor, degree: int) -> int:
    """Validate a knot vector `[..., m]`; return `n_ctrl = m - degree - 1`."""
    _check_degree(degree)
    _check_float("knots", knots)
    if knots.dim() < 1:
        raise NurbsError("knots must have a last dim of length m = n_ctrl + degree + 1, got a scalar")
    m = knots.shape[-1]
    n_ctrl = m - degree - 1
    if n_ctrl < degree + 1:
        raise NurbsError(
            f"knots has {m} entries; degree {degree} needs at least {2 * (degree + 1)} (n_ctrl >= degree + 1)"
        )
    if not bool(torch.isfinite(knots).all()):
        raise NurbsError("knots contain NaN or Inf")
    if bool((knots[..., 1:] < knots[..., :-1]).any()):
        raise NurbsError("knots must be non-decreasing along the last dim")
    if bool((knots[..., -1] <= knots[..., 0]).any()):
        raise NurbsError("knots must span a non-empty domain (last knot > first knot)")
    return n_ctrl


def _as_tau(tau: Tensor | float | Sequence[float], like: Tensor) -> Tensor:
    tau_t = torch.as_tensor(tau, dtype=like.dtype, device=like.device)
    if tau_t.dim() == 0:
        tau_t = tau_t.reshape(1)
    return tau_t


def _check_tau(tau: Tensor, knots: Tensor) -> None:
    if not bool(torch.isfinite(tau).all()):
        raise NurbsError("tau contains NaN or Inf")
    lo = knots[..., :1]
    hi = knots[..., -1:]
    if bool((tau < lo).any()) or bool((tau > hi).any()):
        raise NurbsError(
            f"tau must lie in the knot domain [{float(lo.min())}, {float(hi.max())}]; "
            f"got values in [{float(tau.min())}, {float(tau.max())}]"
        )


def _safe_div(num: Tensor, den: Tensor) -> Tensor:
    """`num / den` where `den > 0`, else 0; gradients stay finite (0/0 := 0)."""
    ok = den > 0
    return torch.where(ok, num / torch.where(ok, den, torch.ones_like(den)), torch.zeros_like(num))


def _basis_levels(tau: Tensor, knots: Tensor, degree: int) -> list[Tensor]:
    """Cox-de Boor levels `N_{i,d}` for `d = 0..degree`, each `[..., T, m - 1 - d]`."""
    m = knots.shape[-1]
    t = knots.unsqueeze(-2)  # [..., 1, m]
    x = tau.unsqueeze(-1)  # [..., T, 1]
    left, right = t[..., :-1], t[..., 1:]
    n0 = ((x >= left) & (x < right)).to(knots.dtype)
    # tau at (or past) the last knot: use the last non-empty span (exact at tau = 1)
    idx = torch.arange(m - 1, device=knots.device)
    last = torch.where(right > left, idx, torch.full_like(idx, -1)).amax(-1, keepdim=True)
    last_onehot = (idx == last).to(knots.dtype)  # [..., 1, m-1]
    n0 = torch.where(x >= t[..., -1:], last_onehot, n0)
    levels = [n0]
    for d in range(1, degree + 1):
        prev = levels[-1]
        t_i, t_id = t[..., : m - 1 - d], t[..., d : m - 1]
        t_i1, t_id1 = t[..., 1 : m - d], t[..., d + 1 : m]
        a = _safe_div(x - t_i, t_id - t_i)
        b = _safe_div(t_id1 - x, t_id1 - t_i1)
        levels.append(a * prev[..., :-1] + b * prev[..., 1:])
    return levels


def _derivative_from_level(prev: Tensor, knots: Tensor, degree: int) -> Tensor:
    """`N'_{i,p} = p N_{i,p-1}/(t_{i+p}-t_i) - p N_{i+1,p-1}/(t_{i+p+1}-t_{i+1})`."""
    m = knots.shape[-1]
    p = degree
    t = knots.unsqueeze(-2)
    c1 = _safe_div(torch.full_like(t[..., : m - 1 - p], float(p)), t[..., p : m - 1] - t[..., : m - 1 - p])
    c2 = _safe_div(torch.full_like(t[..., 1 : m - p], float(p)), t[..., p + 1 : m] - t[..., 1 : m - p])
    return c1 * prev[..., :-1] - c2 * prev[..., 1:]


def clamped_knot_vector(interior: Tensor, degree: int) -> Tensor:
    """`[..., n_ctrl - p - 1]` interior knots -> clamped knot vector `[..., n_ctrl + p + 1]`."""
    _check_degree(degree)
    _check_float("interior", interior)
    shape = (*interior.shape[:-1], degree + 1)
    zeros = torch.zeros(shape, dtype=interior.dtype, device=interior.device)
    ones = torch.ones(shape, dtype=interior.dtype, device=interior.device)
    return torch.cat([zeros, interior, ones], dim=-1)


def uniform_interior_knots(
    n_ctrl: int,
    degree: int,
    shape: Sequence[int] = (),
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Tensor:
    """Uniform interior knots `j / (n_ctrl - p)`, `j = 1..n_ctrl - p - 1`: `[*shape, n_ctrl - p - 1]`."""
    _check_degree(degree)
    if n_ctrl < degree + 1:
        raise NurbsError(f"n_ctrl must be >= degree + 1 = {degree + 1}, got {n_ctrl}")
    k = torch.arange(1, n_ctrl - degree, dtype=dtype, device=device) / (n_ctrl - degree)
    return k.expand(*shape, n_ctrl - degree - 1).clone()


def basis_functions(tau: Tensor, knots: Tensor, degree: int) -> Tensor:
    """B-spline basis `N_{i,p}(tau)`: tau `[..., T]`, knots `[..., m]` -> `[..., T, n_ctrl]`."""
    _check_knots(knots, degree)
    tau = _as_tau(tau, knots)
    _check_tau(tau, knots)
    return _basis_levels(tau, knots, degree)[-1]


def basis_derivatives(tau: Tensor, knots: Tensor, degree: int) -> Tensor:
    """`dN_{i,p}/dtau`: tau `[..., T]`, knots `[..., m]` -> `[..., T, n_ctrl]` (per unit tau)."""
    _check_knots(knots, degree)
    tau = _as_tau(tau, knots)
    _check_tau(tau, knots)
    if degree == 0:
        n = _basis_levels(tau, knots, 0)[-1]
        return torch.zeros_like(n)
    return _derivative_from_level(_basis_levels(tau, knots, degree - 1)[-1], knots, degree)


def _check_curve_inputs(ctrl: Tensor, weights: Tensor, knots: Tensor, degree: int) -> None:
    n_ctrl = _check_knots(knots, degree)
    _check_float("ctrl", ctrl)
    _check_float("weights", weights)
    if ctrl.dim() < 2 or ctrl.shape[-2] != n_ctrl:
        raise NurbsError(
            f"ctrl must be [..., n_ctrl={n_ctrl}, D] for {knots.shape[-1]} knots of degree {degree}, "
            f"got {tuple(ctrl.shape)}"
        )
    if weights.shape[-1:] != (n_ctrl,):
        raise NurbsError(f"weights must be [..., n_ctrl={n_ctrl}], got {tuple(weights.shape)}")
    if not bool((weights > 0).all()) or not bool(torch.isfinite(weights).all()):
        raise NurbsError("weights must be finite and > 0 (the rational denominator must not vanish)")


def _rational(
    ctrl: Tensor, weights: Tensor, knots: Tensor, tau: Tensor, degree: int, derivative: bool
) -> tuple[Tensor, Tensor | None]:
    levels = _basis_levels(tau, knots, degree)
    nw = levels[-1] * weights.unsqueeze(-2)  # [..., T, n]
    den = nw.sum(-1, keepdim=True)  # [..., T, 1]
    curve = torch.matmul(nw, ctrl) / den  # [..., T, D]
    if not derivative:
        return curve, None
    if degree == 0:
        return curve, torch.zeros_like(curve)
    dnw = _derivative_from_level(levels[-2], knots, degree) * weights.unsqueeze(-2)
    # supplementary eq.: T' = (sum N'_i w_i P_i - T sum N'_i w_i) / sum N_i w_i
    vel = (torch.matmul(dnw, ctrl) - curve * dnw.sum(-1, keepdim=True)) / den
    return curve, vel


def nurbs_curve(ctrl: Tensor, weights: Tensor, knots: Tensor, tau: Tensor, degree: int) -> Tensor:
    """`T(tau)`: ctrl `[..., n_ctrl, D]` px, weights `[..., n_ctrl]`, knots `[..., m]`,
    tau `[..., T]` -> `[..., T, D]` px."""
    _check_curve_inputs(ctrl, weights, knots, degree)
    tau = _as_tau(tau, knots)
    _check_tau(tau, knots)
    return _rational(ctrl, weights, knots, tau, degree, derivative=False)[0]


def nurbs_derivative(ctrl: Tensor, weights: Tensor, knots: Tensor, tau: Tensor, degree: int) -> Tensor:
    """`T'(tau)` in px per unit tau, same arguments as `nurbs_curve` -> `[..., T, D]`."""
    _check_curve_inputs(ctrl, weights, knots, degree)
    tau = _as_tau(tau, knots)
    _check_tau(tau, knots)
    vel = _rational(ctrl, weights, knots, tau, degree, derivative=True)[1]
    assert vel is not None
    return vel


def nurbs_curve_and_derivative(
    ctrl: Tensor, weights: Tensor, knots: Tensor, tau: Tensor, degree: int
) -> tuple[Tensor, Tensor]:
    """`(T(tau), T'(tau))`, each `[..., T, D]`, sharing one Cox-de Boor pass."""
    _check_curve_inputs(ctrl, weights, knots, degree)
    tau = _as_tau(tau, knots)
    _check_tau(tau, knots)
    curve, vel = _rational(ctrl, weights, knots, tau, degree, derivative=True)
    assert vel is not None
    return curve, vel


@dataclass
class Trajectory:
    """A per-pixel NURBS displacement trajectory.

    control_points `[..., n_ctrl, 2]` px (`P_1 = 0` is the caller's job, see
    `from_free_points`), weights `[..., n_ctrl]` (> 0), knots `[..., n_ctrl + degree + 1]`.
    """

    control_points: Tensor
    weights: Tensor
    knots: Tensor
    degree: int

    def __post_init__(self) -> None:
        _check_curve_inputs(self.control_points, self.weights, self.knots, self.degree)

    @property
    def n_ctrl(self) -> int:
        return int(self.control_points.shape[-2])

    @classmethod
    def from_free_points(cls, free: Tensor, weights: Tensor, knots: Tensor, degree: int) -> Trajectory:
        """Build from `P_2..P_n` (`free [..., n_ctrl - 1, 2]` px), prepending `P_1 = 0`."""
        _check_float("free", free)
        if free.dim() < 2:
            raise NurbsError(f"free must be [..., n_ctrl - 1, 2], got {tuple(free.shape)}")
        zero = torch.zeros_like(free[..., :1, :])
        return cls(torch.cat([zero, free], dim=-2), weights, knots, degree)

    def _eval(self, tau: Tensor | float | Sequence[float], derivative: bool) -> Tensor:
        scalar = isinstance(tau, int | float) or (isinstance(tau, Tensor) and tau.dim() == 0)
        tau_t = _as_tau(tau, self.knots)
        _check_tau(tau_t, self.knots)
        curve, vel = _rational(self.control_points, self.weights, self.knots, tau_t, self.degree, derivative)
        out = vel if derivative else curve
        assert out is not None
        return out[..., 0, :] if scalar else out

    def at(self, tau: Tensor | float | Sequence[float]) -> Tensor:
        """`T(tau)` px: a float gives `[..., 2]`; `[T]` (broadcast) or `[..., T]` gives `[..., T, 2]`."""
        return self._eval(tau, derivative=False)

    def velocity(self, tau: Tensor | float | Sequence[float]) -> Tensor:
        """`T'(tau)` px per unit tau, shaped like `at`."""
        return self._eval(tau, derivative=True)

    def at_and_velocity(self, tau: Tensor | Sequence[float]) -> tuple[Tensor, Tensor]:
        """`(T(tau), T'(tau))` for tau `[T]` or `[..., T]`, each `[..., T, 2]`, one basis pass."""
        tau_t = _as_tau(tau, self.knots)
        _check_tau(tau_t, self.knots)
        curve, vel = _rational(self.control_points, self.weights, self.knots, tau_t, self.degree, True)
        assert vel is not None
        return curve, vel


def fit_trajectory(
    points: Tensor, taus: Tensor | Sequence[float], weights: Tensor, knots: Tensor, degree: int
) -> Trajectory:
    """Least-squares NURBS through samples of a displacement curve, with `P_1 = 0` pinned.

    points `[..., T, 2]` px at taus `[T]` in [0, 1]; weights `[..., n_ctrl]` and knots fixed. The rational
    basis is linear in the control points, so this is one batched `lstsq` for `P_2..P_n`. Returns the
    `Trajectory`; needs `T >= n_ctrl - 1` distinct taus.
    """
    _check_float("points", points)
    if points.dim() < 2 or points.shape[-1] != 2:
        raise NurbsError(f"points must be [..., T, 2], got {tuple(points.shape)}")
    tau_t = _as_tau(taus, knots)
    if tau_t.dim() != 1 or tau_t.shape[0] != points.shape[-2]:
        raise NurbsError(f"taus must be [T={points.shape[-2]}], got {tuple(tau_t.shape)}")
    if tau_t.shape[0] < weights.shape[-1] - 1:
        raise NurbsError(f"{tau_t.shape[0]} samples cannot fix {weights.shape[-1] - 1} free control points")
    _check_tau(tau_t, knots)
    lead = points.shape[:-2]
    nb = basis_functions(tau_t.expand(*lead, -1), knots.expand(*lead, -1), degree) * weights.unsqueeze(-2)
    basis = nb / nb.sum(-1, keepdim=True)  # [..., T, n_ctrl]
    free = torch.linalg.lstsq(basis[..., 1:], points).solution  # [..., n_ctrl - 1, 2]
    return Trajectory.from_free_points(free, weights.expand(*lead, -1), knots.expand(*lead, -1), degree)


def _interior_from_key_times(key_times: Tensor, degree: int, eps: float) -> Tensor:
    """NURBS Book eq. 9.8 knot averaging: knot j = mean(key[j : j + p]), j = 1..n_ctrl - p - 1 (0-based).

    Section 3.3.1 writes n - p + 1 sliding windows, which does not fit a clamped vector; eq. 9.8
    keeps the inner n - p - 1 of them (drops the first and last window).
    """
    n_ctrl = key_times.shape[-1]
    n_int = n_ctrl - degree - 1
    if n_int == 0:
        return key_times[..., :0]
    windows = key_times.unfold(-1, degree, 1)[..., 1 : 1 + n_int, :]  # [..., n_int, p]
    return windows.mean(-1).clamp(eps, 1.0 - eps)


@torch.no_grad()
def density_knots_and_weights(
    density: Tensor,
    n_ctrl: int = 5,
    degree: int = 3,
    knot_eps: float = KNOT_EPS,
    min_weight: float = MIN_WEIGHT,
    exclude_first: bool = False,
) -> tuple[Tensor, Tensor, Tensor]:
    """Density-aware adaptation (section 3.3.1) from `D_s` with the sub-block axis last.

    density `[..., N_a]` (>= 0, finite) -> knots `[..., n_ctrl + degree + 1]`,
    weights `[..., n_ctrl]` (sum 1), key_times `[..., n_ctrl]` (`i_j / N_a`, 1-based `i_j`,
    ascending). No gradient flows. exclude_first: select among sub-blocks `2..N_a` only
    (sub-block 1 has no temporal volume; `ModelConfig.first_block`).

    Ties: a stable descending sort picks the EARLIER sub-block among equal densities, so an
    all-zero density selects sub-blocks `1..n_ctrl` with uniform weights; the result is
    deterministic and finite. Softmax weights are floored at `min_weight` and renormalised.
    """
    _check_degree(degree)
    _check_float("density", density)
    if density.dim() < 1:
        raise NurbsError("density must be [..., N_a], got a scalar")
    n_a = density.shape[-1]
    first = int(bool(exclude_first))  # 0-based index of the first selectable sub-block
    if n_ctrl < degree + 1 or n_ctrl > n_a - first:
        raise NurbsError(
            f"n_ctrl must be in [degree + 1 = {degree + 1}, selectable sub-blocks = {n_a - first}], "
            f"got {n_ctrl}"
        )
    if not bool(torch.isfinite(density).all()):
        raise NurbsError("density contains NaN or Inf")
    order = torch.sort(density[..., first:], dim=-1, descending=True, stable=True).indices[..., :n_ctrl]
    idx = torch.sort(order, dim=-1).values + first  # time order, 0-based
    key_times = (idx + 1).to(density.dtype) / n_a
    selected = torch.gather(density, -1, idx)
    weights = torch.softmax(selected, dim=-1).clamp_min(min_weight)
    weights = weights / weights.sum(-1, keepdim=True)
    knots = clamped_knot_vector(_interior_from_key_times(key_times, degree, knot_eps), degree)
    return knots, weights, key_times


def uniform_key_indices(n_ctrl: int, n_a: int) -> list[int]:
    """UniForm key sub-blocks (1-based): `ceil(j N_a / n_ctrl)`, `j = 1..n_ctrl` (ends at `N_a`)."""
    if n_ctrl < 1 or n_ctrl > n_a:
        raise NurbsError(f"n_ctrl must be in [1, N_a = {n_a}], got {n_ctrl}")
    return [-(-j * n_a // n_ctrl) for j in range(1, n_ctrl + 1)]


def uniform_knots_and_weights(
    shape: Sequence[int],
    n_ctrl: int = 5,
    degree: int = 3,
    n_a: int = 6,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """The UniForm variant: uniform interior knots, unit weights (a clamped B-spline).

    Returns knots `[*shape, n_ctrl + degree + 1]`, weights `[*shape, n_ctrl]` (ones) and
    key_times `[*shape, n_ctrl]` = `uniform_key_indices(n_ctrl, n_a) / n_a`.
    """
    # Paper silent on UniForm query times: evenly spread sub-blocks ending at the window end.
    knots = clamped_knot_vector(uniform_interior_knots(n_ctrl, degree, shape, dtype, device), degree)
    weights = torch.ones((*shape, n_ctrl), dtype=dtype, device=device)
    keys = torch.tensor(uniform_key_indices(n_ctrl, n_a), dtype=dtype, device=device) / n_a
    return knots, weights, keys.expand(*shape, n_ctrl).clone()
