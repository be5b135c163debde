"""Event Kymograph (paper eq. 2), sub-blocks and density map against direct per-event sums."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba_paths import numpy_path, random_windows

from emotive_core.events import InvalidEventsError, make_events
from emotive_core.representations import (
    density_map,
    event_kymograph,
    event_voxel,
    event_voxel_and_kymograph,
    split_subblocks,
    subblock_counts,
)


def tri(a: float) -> float:
    return max(0.0, 1.0 - abs(a))


def gauss(a: float, sigma: float, truncate: float = 3.0) -> float:
    """g(a | sigma) = exp(-(a / sigma)^2), cut beyond ceil(truncate sigma) bins (0: delta)."""
    if sigma == 0:
        return 1.0 if a == 0 else 0.0
    return math.exp(-((a / sigma) ** 2)) if abs(a) <= math.ceil(truncate * sigma) else 0.0


def bin_position(t: int, t0: int, t1: int, bins: int) -> float:
    """Event time in bin units, centre of bin c at c."""
    return (t - t0) * bins / (t1 - t0) - 0.5


def reference_kymograph(
    ev: np.ndarray,
    xy: np.ndarray | None,
    sensor: tuple[int, int],
    t0: int,
    t1: int,
    bins: int,
    sigma: float,
    continuous: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Direct sums K(c, x) = sum_i p_i k(x - x_i) G(c, u_i) at the bin centres.

    continuous: G = g(c - u_i) (paper eq. 2 sampled at the centres). Otherwise the documented
    discrete model G = sum_m g(c - m) k(m - u_i) (linear split to integer bins m, then blur).
    """
    height, width = sensor
    kx = [[0.0] * width for _ in range(bins)]
    ky = [[0.0] * height for _ in range(bins)]
    for i in range(ev.size):
        pol = 2.0 * int(ev["p"][i]) - 1.0
        u = bin_position(int(ev["t"][i]), t0, t1, bins)
        xi, yi = (float(ev["x"][i]), float(ev["y"][i])) if xy is None else (float(xy[i, 0]), float(xy[i, 1]))
        if not (-1 < xi < width and -1 < yi < height):
            continue
        for c in range(bins):
            if continuous:
                g = math.exp(-(((c - u) / sigma) ** 2))
            else:
                g = sum(gauss(c - m, sigma) * tri(m - u) for m in (math.floor(u), math.floor(u) + 1))
            if g == 0.0:
                continue
            for x in range(width):
                kx[c][x] += pol * tri(x - xi) * g
            for y in range(height):
                ky[c][y] += pol * tri(y - yi) * g
    return np.array(kx), np.array(ky)


def random_events(rng: np.random.Generator, n: int, sensor: tuple[int, int], t0: int, t1: int) -> np.ndarray:
    height, width = sensor
    t = np.sort(rng.integers(t0, t1, n))
    return make_events(rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n))


@pytest.mark.parametrize(("bins", "sigma"), [(24, 1.0), (24, 0.5), (12, 2.5), (18, 0.0)])
def test_integer_coords_match_discrete_model(bins: int, sigma: float) -> None:
    rng = np.random.default_rng(bins)
    sensor, t0, t1 = (5, 7), 2_000, 102_000
    ev = random_events(rng, 200, sensor, t0, t1)
    ev["t"][:3] = [t0, t0, t1]  # window ends: nothing is lost there
    k = event_kymograph(ev, sensor, t0, t1, num_bins=bins, sigma_bins=sigma)
    assert k.kx.shape == (bins, 7) and k.ky.shape == (bins, 5) and k.kx.dtype == np.float32
    want_x, want_y = reference_kymograph(ev, None, sensor, t0, t1, bins, sigma, continuous=False)
    np.testing.assert_allclose(k.kx, want_x, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(k.ky, want_y, rtol=1e-5, atol=1e-5)
    # Both projections carry the same signed mass per time bin.
    np.testing.assert_allclose(k.kx.sum(axis=1), k.ky.sum(axis=1), atol=1e-4)


def test_float_coords_match_discrete_model_and_count_drops() -> None:
    rng = np.random.default_rng(3)
    sensor, t0, t1, n = (4, 6), 0, 60_000, 150
    ev = random_events(rng, n, sensor, t0, t1)
    xy = np.stack([rng.uniform(-1.5, 6.5, n), rng.uniform(-1.5, 4.5, n)], axis=1)
    k = event_kymograph(ev, sensor, t0, t1, num_bins=12, sigma_bins=1.5, xy=xy)
    want_x, want_y = reference_kymograph(ev, xy, sensor, t0, t1, 12, 1.5, continuous=False)
    np.testing.assert_allclose(k.kx, want_x, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(k.ky, want_y, rtol=1e-5, atol=1e-5)
    assert k.dropped == sum(not (-1 < x < 6 and -1 < y < 4) for x, y in xy) > 0


@pytest.mark.parametrize("sigma", [1.0, 2.0, 4.0])
def test_close_to_continuous_gaussian(sigma: float) -> None:
    """Linear interpolation of the sampled g errs by at most max|g''| / 8 = 1 / (4 sigma^2) per
    event, plus the cut at 3 sigma (exp(-9) < 1.3e-4): the stated tolerance, per event."""
    rng = np.random.default_rng(int(sigma * 10))
    sensor, t0, t1, n = (3, 4), 0, 100_000, 60
    ev = random_events(rng, n, sensor, t0, t1)
    ev["x"][:] = 1
    ev["p"][:] = 1  # same sign, one column: errors cannot cancel, bound is n per-event bounds
    k = event_kymograph(ev, sensor, t0, t1, num_bins=40, sigma_bins=sigma)
    want_x, _ = reference_kymograph(ev, None, sensor, t0, t1, 40, sigma, continuous=True)
    err = np.abs(k.kx - want_x).max()
    assert err <= n * (1 / (4 * sigma**2) + 1.3e-4)
    one = make_events([2], [0], [37_123], [1])  # one event: the bound itself
    k1 = event_kymograph(one, sensor, t0, t1, num_bins=40, sigma_bins=sigma)
    w1, _ = reference_kymograph(one, None, sensor, t0, t1, 40, sigma, continuous=True)
    assert np.abs(k1.kx - w1).max() <= 1 / (4 * sigma**2) + 1.3e-4
    assert np.abs(k1.kx - w1).max() > 0  # it is an approximation, not the same formula


def test_edge_cases() -> None:
    sensor, t0, t1 = (3, 5), 0, 1200
    empty = make_events([], [], np.array([], np.int64), [])
    k = event_kymograph(empty, sensor, t0, t1, num_bins=12)
    assert k.kx.shape == (12, 5) and not k.kx.any() and not k.ky.any() and k.dropped == 0
    start = make_events([4], [2], [t0], [1])  # u = -0.5: split between bin -1 (blurred in) and 0
    k = event_kymograph(start, sensor, t0, t1, num_bins=12, sigma_bins=0.0)
    assert k.kx[0, 4] == 0.5 and k.kx.sum() == 0.5 and k.ky[0, 2] == 0.5
    k = event_kymograph(start, sensor, t0, t1, num_bins=12, sigma_bins=1.0)
    assert k.kx[0, 4] == pytest.approx(0.5 + 0.5 * math.exp(-1))
    last = make_events([0, 0], [1, 1], [t1 - 1, t1 - 1], [0, 0])  # t_end - 1: near the last centre
    k = event_kymograph(last, sensor, t0, t1, num_bins=12, sigma_bins=0.0)
    u = bin_position(t1 - 1, t0, t1, 12)
    assert k.kx[11, 0] == pytest.approx(-2 * (1 - (u - 11)))
    assert k.kx[:11].sum() == 0


def test_split_subblocks() -> None:
    k = np.arange(120 * 5, dtype=np.float32).reshape(120, 5)
    s = split_subblocks(k, 6)
    assert s.shape == (6, 20, 5)
    for n in range(6):
        np.testing.assert_array_equal(s[n], k[20 * n : 20 * (n + 1)])
    with pytest.raises(InvalidEventsError, match="T_k = 120 bins is not divisible by num_subblocks = 7"):
        split_subblocks(k, 7)
    with pytest.raises(InvalidEventsError, match=r"\[T_k, L\]"):
        split_subblocks(k[None], 6)


def test_subblock_counts_match_loop() -> None:
    rng = np.random.default_rng(9)
    sensor, t0, t1, na = (5, 8), 500, 60_500, 6
    ev = random_events(rng, 300, sensor, t0, t1)
    ev["t"][-1] = t1  # the closed end joins the last sub-block
    kx, ky = subblock_counts(ev, sensor, t0, t1, na)
    want_x, want_y = np.zeros((na, 8)), np.zeros((na, 5))
    for i in range(ev.size):
        n = next(j for j in range(na) if int(ev["t"][i]) < t0 + (j + 1) * (t1 - t0) / na or j == na - 1)
        want_x[n, ev["x"][i]] += 1
        want_y[n, ev["y"][i]] += 1
    np.testing.assert_array_equal(kx, want_x)
    np.testing.assert_array_equal(ky, want_y)
    xy = np.stack([rng.uniform(-1.5, 8.5, 300), rng.uniform(-1.5, 5.5, 300)], axis=1)
    fx, fy = subblock_counts(ev, sensor, t0, t1, na, xy=xy)
    want_x, want_y = np.zeros((na, 8)), np.zeros((na, 5))
    for i in range(ev.size):
        x, y = xy[i]
        if not (-1 < x < 8 and -1 < y < 5):
            continue
        n = min(int((int(ev["t"][i]) - t0) * na // (t1 - t0)), na - 1)
        for c in range(8):
            want_x[n, c] += tri(c - x)
        for r in range(5):
            want_y[n, r] += tri(r - y)
    np.testing.assert_allclose(fx, want_x, atol=1e-5)
    np.testing.assert_allclose(fy, want_y, atol=1e-5)


@pytest.mark.parametrize(("height", "width", "f"), [(16, 24, 8), (13, 21, 8), (5, 7, 3), (4, 4, 1)])
def test_density_map_matches_full_outer_product(height: int, width: int, f: int) -> None:
    rng = np.random.default_rng(height * width)
    kx = rng.integers(0, 50, (6, width)).astype(np.float32)
    ky = rng.integers(0, 50, (6, height)).astype(np.float32)
    got = density_map(kx, ky, f)
    hd, wd = -(-height // f), -(-width // f)
    full = np.zeros((6, hd * f, wd * f))
    full[:, :height, :width] = np.einsum("nx,ny->nyx", kx, ky)  # E_s(n, y, x), zero-padded
    want = full.reshape(6, hd, f, wd, f).mean(axis=(2, 4))
    assert got.shape == (6, hd, wd) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=1e-6)
    with pytest.raises(InvalidEventsError, match="sub-block counts differ"):
        density_map(kx, ky[:5], f)


def test_combined_equals_separate() -> None:
    rng = np.random.default_rng(4)
    sensor, t0, t1 = (6, 10), 0, 100_000
    ev = random_events(rng, 500, sensor, t0, t1)
    vox, kym = event_voxel_and_kymograph(ev, sensor, t0, t1, kymograph_bins=24, sigma_bins=1.0)
    np.testing.assert_array_equal(vox, event_voxel(ev, sensor, t0, t1))
    alone = event_kymograph(ev, sensor, t0, t1, num_bins=24, sigma_bins=1.0)
    np.testing.assert_array_equal(kym.kx, alone.kx)
    np.testing.assert_array_equal(kym.ky, alone.ky)


def test_bad_parameters_raise() -> None:
    ev = make_events([1], [1], [10], [1])
    with pytest.raises(InvalidEventsError, match="sigma_bins"):
        event_kymograph(ev, (3, 3), 0, 100, sigma_bins=-1.0)
    with pytest.raises(InvalidEventsError, match="num_bins"):
        event_kymograph(ev, (3, 3), 0, 100, num_bins=0)
    with pytest.raises(InvalidEventsError, match=r"events\.y: 1 of 1 events have y >= height 1"):
        event_kymograph(ev, (1, 3), 0, 100)
    with pytest.raises(InvalidEventsError, match="num_subblocks"):
        subblock_counts(ev, (3, 3), 0, 100, 0)


# ---------------------------------------------------------------- numba path against the numpy path


@pytest.mark.usefixtures("require_numba")
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    random_windows(),
    st.integers(1, 30),
    st.sampled_from([0.0, 0.5, 1.0, 2.5]),
    st.integers(1, 8),
    st.integers(1, 8),
    st.booleans(),
)
def test_numba_equals_numpy_path(
    win: tuple[np.ndarray, np.ndarray, tuple[int, int], int, int],
    bins: int,
    sigma: float,
    na: int,
    vbins: int,
    rectified: bool,
) -> None:
    """Kymograph, sub-block counts and the fused one-pass build, both paths, float32 tolerance."""
    ev, xy, sensor, t0, t1 = win
    kw = {"xy": xy} if rectified else {}
    k = event_kymograph(ev, sensor, t0, t1, bins, sigma, **kw)
    cx, cy = subblock_counts(ev, sensor, t0, t1, na, **kw)
    opts = {"kymograph_bins": bins, "sigma_bins": sigma, "num_subblocks": na, **kw}
    vox, fused = event_voxel_and_kymograph(ev, sensor, t0, t1, voxel_bins=vbins, normalize=False, **opts)
    with numpy_path():
        want = event_kymograph(ev, sensor, t0, t1, bins, sigma, **kw)
        want_cx, want_cy = subblock_counts(ev, sensor, t0, t1, na, **kw)
        want_vox = event_voxel(ev, sensor, t0, t1, vbins, normalize=False, **kw)
        _, np_fused = event_voxel_and_kymograph(ev, sensor, t0, t1, voxel_bins=vbins, **opts)
    for got in (k, fused):
        assert got.kx.dtype == np.float32 and got.dropped == want.dropped
        np.testing.assert_allclose(got.kx, want.kx, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got.ky, want.ky, rtol=1e-5, atol=1e-5)
    for a, b in ((cx, want_cx), (cy, want_cy), (fused.counts_x, want_cx), (fused.counts_y, want_cy)):
        assert a is not None and a.dtype == np.float32
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np_fused.counts_x, want_cx)
    np.testing.assert_allclose(vox, want_vox, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize(("span", "na"), [(649_416, 8), (845_480, 5), (999_999, 7), (1_000_003, 6)])
@pytest.mark.parametrize("rectified", [False, True])
def test_subblock_edges_exact(span: int, na: int, rectified: bool) -> None:
    """Sub-block n starts at `t_start + ceil(n dt / N_a)` exactly (integer arithmetic): events at
    each edge and one microsecond before it, at t ~ 1.6e15 us. The first two (span, N_a) put
    edges where `rel * (N_a / dt)` in float64 rounds below the integer."""
    t0 = 1_600_000_000_000_123
    edges = [-(-(n * span) // na) for n in range(1, na)]  # first rel of sub-block n
    rel = np.array([0, span] + [e + d for e in edges for d in (-1, 0)], np.int64)
    zeros = np.zeros(rel.size, np.int64)
    ev = make_events(np.arange(rel.size) % 4, zeros, t0 + rel, zeros + 1)
    xy = np.stack([ev["x"], ev["y"]], axis=1).astype(np.float64) if rectified else None
    kx, _ = subblock_counts(ev, (1, 4), t0, t0 + span, na, xy=xy)
    want = np.zeros((na, 4))
    for i, r in enumerate(rel.tolist()):
        want[min(r * na // span, na - 1), i % 4] += 1
    np.testing.assert_array_equal(kx, want)


def test_fused_counts_only_when_asked() -> None:
    ev = make_events([0, 1], [1, 0], [0, 50], [1, 0])
    _, k = event_voxel_and_kymograph(ev, (2, 2), 0, 100, kymograph_bins=6)
    assert k.counts_x is None and k.counts_y is None
    _, k = event_voxel_and_kymograph(ev, (2, 2), 0, 100, kymograph_bins=6, num_subblocks=2)
    np.testing.assert_array_equal(k.counts_x, [[1, 0], [0, 1]])
    np.testing.assert_array_equal(k.counts_y, [[0, 1], [1, 0]])
    with pytest.raises(InvalidEventsError, match="num_subblocks"):
        event_voxel_and_kymograph(ev, (2, 2), 0, 100, num_subblocks=0)
    with pytest.raises(InvalidEventsError, match="kymograph_bins"):
        event_voxel_and_kymograph(ev, (2, 2), 0, 100, kymograph_bins=0)
