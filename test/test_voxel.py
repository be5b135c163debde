"""Event Voxel (paper eq. 1) against a per-event loop straight from the equation, and E-RAFT."""

from __future__ import annotations

import contextlib
import math
import statistics

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba_paths import numpy_path, random_windows

from emotive_core.events import InvalidEventsError, make_events
from emotive_core.representations import backend, event_voxel, event_voxel_and_dropped
from emotive_core.representations.jit import normalize_inplace
from emotive_core.representations.voxel import normalize_voxel


def tri(a: float) -> float:
    """The paper's triangular kernel k(a) = max(0, 1 - |a|)."""
    return max(0.0, 1.0 - abs(a))


def reference_voxel(
    ev: np.ndarray,
    xy: np.ndarray | None,
    height: int,
    width: int,
    bins: int,
    t0: int,
    t1: int,
    normalize: bool,
) -> np.ndarray:
    """V(x, y, b) = sum_i p_i k(x - x_i) k(y - y_i) k(b - t*_i), one event at a time."""
    vox = [[[0.0] * width for _ in range(height)] for _ in range(bins)]
    for i in range(ev.size):
        pol = 2.0 * int(ev["p"][i]) - 1.0
        ts = (bins - 1) * (int(ev["t"][i]) - t0) / (t1 - t0)
        xi, yi = (float(ev["x"][i]), float(ev["y"][i])) if xy is None else (float(xy[i, 0]), float(xy[i, 1]))
        for b in range(bins):
            kt = tri(b - ts)
            if kt == 0.0:
                continue
            for yy in range(math.floor(yi) - 1, math.floor(yi) + 3):
                for xx in range(math.floor(xi) - 1, math.floor(xi) + 3):
                    if 0 <= yy < height and 0 <= xx < width:
                        vox[b][yy][xx] += pol * kt * tri(xx - xi) * tri(yy - yi)
    out = np.array(vox)
    if normalize:
        nz = [
            (b, y, x) for b in range(bins) for y in range(height) for x in range(width) if vox[b][y][x] != 0
        ]
        vals = [vox[b][y][x] for b, y, x in nz]
        if vals:
            mean = statistics.fmean(vals)
            std = statistics.stdev(vals) if len(vals) > 1 else 0.0
            for (b, y, x), v in zip(nz, vals, strict=True):
                out[b, y, x] = (v - mean) / std if std > 0 else v - mean
    return out


def random_events(rng: np.random.Generator, n: int, height: int, width: int, t0: int, t1: int) -> np.ndarray:
    t = np.sort(rng.integers(t0, t1, n))
    return make_events(rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n))


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize(("bins", "t0"), [(7, 0), (7, 1_600_000_000_000_000), (1, 5), (3, -40_000)])
def test_integer_coords_match_reference(normalize: bool, bins: int, t0: int) -> None:
    rng = np.random.default_rng(bins + int(normalize))
    height, width, t1 = 6, 9, t0 + 100_000
    ev = random_events(rng, 300, height, width, t0, t1)
    got = event_voxel(ev, (height, width), t0, t1, num_bins=bins, normalize=normalize)
    assert got.shape == (bins, height, width) and got.dtype == np.float32
    want = reference_voxel(ev, None, height, width, bins, t0, t1, normalize)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("normalize", [False, True])
def test_float_coords_match_reference_and_count_drops(normalize: bool) -> None:
    rng = np.random.default_rng(7)
    height, width, t0, t1, n = 5, 8, 1000, 51_000, 250
    ev = random_events(rng, n, height, width, t0, t1)
    xy = np.stack([rng.uniform(-1.6, width + 0.6, n), rng.uniform(-1.6, height + 0.6, n)], axis=1)
    xy[:3] = [[-1.0, 2.0], [width - 1.0, height - 1.0], [0.0, -0.999]]  # border cases
    got, dropped = event_voxel_and_dropped(ev, (height, width), t0, t1, normalize=normalize, xy=xy)
    want = reference_voxel(ev, xy, height, width, 7, t0, t1, normalize)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    off = sum(not (-1 < x < width and -1 < y < height) for x, y in xy)
    assert dropped == off > 0
    assert xy[0, 0] == -1.0  # exactly -1 touches no pixel: dropped; the others are kept


def test_integer_xy_equals_integer_path() -> None:
    rng = np.random.default_rng(11)
    ev = random_events(rng, 400, 7, 5, 0, 10_000)
    xy = np.stack([ev["x"], ev["y"]], axis=1).astype(np.float64)
    for normalize in (False, True):
        a = event_voxel(ev, (7, 5), 0, 10_000, normalize=normalize)
        b, dropped = event_voxel_and_dropped(ev, (7, 5), 0, 10_000, normalize=normalize, xy=xy)
        assert dropped == 0
        np.testing.assert_allclose(a, b, atol=1e-6)


def eraft_voxel(ev: np.ndarray, height: int, width: int, bins: int, t0: int, t1: int) -> np.ndarray:
    """E-RAFT's VoxelGrid.convert (trilinear put_, then its normalisation), window-scaled time."""
    x = torch.from_numpy(ev["x"].astype(np.float32))
    y = torch.from_numpy(ev["y"].astype(np.float32))
    tn = torch.from_numpy(((bins - 1) * (ev["t"] - t0) / (t1 - t0)).astype(np.float32))
    value = torch.from_numpy(ev["p"].astype(np.float32)) * 2 - 1
    grid = torch.zeros(bins, height, width)
    x0, y0, ti = x.int(), y.int(), tn.int()
    for xl in (x0, x0 + 1):
        for yl in (y0, y0 + 1):
            for tl in (ti, ti + 1):
                mask = (xl < width) & (xl >= 0) & (yl < height) & (yl >= 0) & (tl >= 0) & (tl < bins)
                w = value * (1 - (xl - x).abs()) * (1 - (yl - y).abs()) * (1 - (tl - tn).abs())
                idx = height * width * tl.long() + width * yl.long() + xl.long()
                grid.put_(idx[mask], w[mask], accumulate=True)
    nz = torch.nonzero(grid, as_tuple=True)
    mean, std = grid[nz].mean(), grid[nz].std()
    grid[nz] = (grid[nz] - mean) / std
    return grid.numpy()


def test_matches_eraft_voxel_grid_at_scale() -> None:
    rng = np.random.default_rng(5)
    height, width = 48, 64
    ev = random_events(rng, 20_000, height, width, 0, 100_000)
    got = event_voxel(ev, (height, width), 0, 100_000, num_bins=7)
    np.testing.assert_allclose(got, eraft_voxel(ev, height, width, 7, 0, 100_000), atol=2e-4)


def test_edge_cases() -> None:
    sensor, t0, t1 = (4, 6), 100, 1100
    empty = make_events([], [], np.array([], np.int64), [])
    assert not event_voxel(empty, sensor, t0, t1).any()
    one = make_events([2], [3], [t0], [0])  # exactly at t_start: all in bin 0
    v = event_voxel(one, sensor, t0, t1, normalize=False)
    assert v[0, 3, 2] == -1.0 and np.count_nonzero(v) == 1
    assert not event_voxel(one, sensor, t0, t1).any()  # one cell: E-RAFT subtracts the mean only
    last = make_events([1, 1, 4], [0, 0, 2], [t1 - 1] * 3, [1, 1, 1])  # all at t_end - 1
    v = event_voxel(last, sensor, t0, t1, normalize=False)
    frac = 6 * (t1 - 1 - t0) / (t1 - t0)  # t* = 5.994
    assert v[6, 0, 1] == pytest.approx(2 * (frac - 5)) and v[5, 0, 1] == pytest.approx(2 * (6 - frac))
    assert v[6, 2, 4] == pytest.approx(frac - 5)
    assert v[:5].sum() == 0
    end = make_events([5], [0], [t1], [1])  # the closed end: all in the last bin
    v = event_voxel(end, sensor, t0, t1, normalize=False)
    assert v[6, 0, 5] == 1.0 and np.count_nonzero(v) == 1


def test_bad_input_raises() -> None:
    ev = make_events([1, 7], [0, 1], [0, 5], [0, 1])
    with pytest.raises(InvalidEventsError, match=r"events\.x: 1 of 2 .*width 6"):
        event_voxel(ev, (4, 6), 0, 10)
    ok = make_events([1, 2], [0, 1], [0, 50], [0, 1])
    with pytest.raises(InvalidEventsError, match=r"events\.t: 1 of 2 events outside the window \[0, 10\]"):
        event_voxel(ok, (4, 6), 0, 10)
    with pytest.raises(InvalidEventsError, match="t_end"):
        event_voxel(ok, (4, 6), 50, 50)
    with pytest.raises(InvalidEventsError, match="num_bins"):
        event_voxel(ok, (4, 6), 0, 100, num_bins=0)
    with pytest.raises(InvalidEventsError, match=r"xy: expected shape \(2, 2\)"):
        event_voxel(ok, (4, 6), 0, 100, xy=np.zeros((3, 2)))


# ---------------------------------------------------------------- numba path against the numpy path




def test_backend_switch() -> None:
    with numpy_path():
        assert backend() == "numpy"
    assert backend() in ("numba", "numpy")


@pytest.mark.usefixtures("require_numba")
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_windows(), st.integers(1, 8), st.booleans())
def test_numba_equals_numpy_path(
    win: tuple[np.ndarray, np.ndarray, tuple[int, int], int, int], bins: int, rectified: bool
) -> None:
    ev, xy, sensor, t0, t1 = win
    kw = {"xy": xy} if rectified else {}
    got, dropped = event_voxel_and_dropped(ev, sensor, t0, t1, bins, normalize=False, **kw)
    with numpy_path():
        want, want_dropped = event_voxel_and_dropped(ev, sensor, t0, t1, bins, normalize=False, **kw)
    assert got.dtype == np.float32 and got.shape == want.shape
    assert dropped == want_dropped
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.usefixtures("require_numba")
@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.sampled_from([0.0, 0.0, 0.0, 1.0, -1.0, 0.25, 3.5, -7.125, 1e-3]), min_size=0, max_size=40),
    st.integers(0, 2**32 - 1),
)
def test_numba_normalization_equals_numpy(values: list[float], seed: int) -> None:
    grid = np.asarray(values, np.float32) * np.random.default_rng(seed).uniform(0.5, 2.0, len(values))
    grid = grid.astype(np.float32)
    want = normalize_voxel(grid.astype(np.float64))
    got = normalize_inplace(grid.copy())
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


@pytest.mark.usefixtures("require_numba")
@pytest.mark.parametrize("rectified", [False, True])
def test_numba_normalized_equals_numpy_at_scale(rectified: bool) -> None:
    rng = np.random.default_rng(21)
    height, width = 30, 40
    ev = random_events(rng, 20_000, height, width, 0, 100_000)
    xy = np.stack([ev["x"] + rng.uniform(-1, 1, ev.size), ev["y"] + rng.uniform(-1, 1, ev.size)], axis=1)
    kw = {"xy": xy} if rectified else {}
    got = event_voxel(ev, (height, width), 0, 100_000, **kw)
    with numpy_path():
        want = event_voxel(ev, (height, width), 0, 100_000, **kw)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_strided_and_read_only_events() -> None:
    rng = np.random.default_rng(8)
    ev = random_events(rng, 600, 5, 6, 0, 10_000)
    strided = ev[::3]
    ro = np.frombuffer(ev.tobytes(), dtype=ev.dtype)
    assert not strided.flags.c_contiguous and not ro.flags.writeable
    np.testing.assert_allclose(
        event_voxel(strided, (5, 6), 0, 10_000, normalize=False),
        reference_voxel(strided, None, 5, 6, 7, 0, 10_000, False),
        atol=1e-5,
    )
    np.testing.assert_allclose(
        event_voxel(ro, (5, 6), 0, 10_000), reference_voxel(ev, None, 5, 6, 7, 0, 10_000, True), atol=1e-5
    )


@pytest.mark.parametrize("same_sign", [True, False])
def test_float32_accumulation_of_a_hot_pixel(same_sign: bool) -> None:
    """200k events on one pixel (~33k per bin): the float32 sums stay within 5e-5 of the sum of
    |contributions| (math.fsum of the exact per-event weights is the reference)."""
    rng = np.random.default_rng(2)
    n, t1 = 200_000, 100_000
    t = np.sort(rng.integers(0, t1, n))
    p = np.ones(n, np.int64) if same_sign else rng.integers(0, 2, n)
    ev = make_events(np.full(n, 3), np.full(n, 2), t, p)
    got = event_voxel(ev, (4, 5), 0, t1, num_bins=7, normalize=False)
    ts = 6 * t / t1
    b0 = np.minimum(ts.astype(np.int64), 5)
    frac, pol = ts - b0, 2.0 * p - 1
    for b in range(7):
        lo, up = b0 == b, b0 == b - 1
        contrib = np.concatenate([pol[lo] * (1 - frac[lo]), pol[up] * frac[up]])
        assert abs(float(got[b, 2, 3]) - math.fsum(contrib)) <= 5e-5 * np.abs(contrib).sum()
    assert np.count_nonzero(got) == 7


@pytest.mark.parametrize("force_numpy", [False, True])
def test_bad_events_raise_on_both_paths(force_numpy: bool) -> None:
    ctx = numpy_path() if force_numpy else contextlib.nullcontext()
    good = make_events([1, 2, 3], [0, 1, 2], [0, 5, 9], [0, 1, 1])
    bad_p = good.copy()
    bad_p["p"][1] = -1
    with ctx:
        with pytest.raises(InvalidEventsError, match=r"events\.p: 1 of 3 events have polarity outside"):
            event_voxel(bad_p, (4, 6), 0, 10)
        bad_p["p"][1] = 2
        with pytest.raises(InvalidEventsError, match=r"events\.p: 1 of 3 .*first bad index 1 \(p=2\)"):
            event_voxel(bad_p, (4, 6), 0, 10, xy=np.zeros((3, 2)))
        with pytest.raises(InvalidEventsError, match=r"events\.y: 1 of 3 events have y >= height 2"):
            event_voxel(good, (2, 6), 0, 10)
        with pytest.raises(InvalidEventsError, match=r"events\.t: 1 of 3 events outside the window \[0, 8\]"):
            event_voxel(good, (4, 6), 0, 8, xy=np.zeros((3, 2)))
        xy = np.zeros((3, 2))
        xy[2, 1] = np.nan
        with pytest.raises(InvalidEventsError, match=r"xy: 1 of 3 rows are not finite; first bad index 2"):
            event_voxel(good, (4, 6), 0, 10, xy=xy)
