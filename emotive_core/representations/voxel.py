"""Event Voxel (paper eq. 1): `V(x, y, b) = sum_i p_i k(x - x_i) k(y - y_i) k(b - t*_i)`.

`k(a) = max(0, 1 - |a|)`; `t*_i = (B - 1)(t_i - t_start) / (t_end - t_start)` (E-RAFT's
scaling: bin 0 on the window start, bin B - 1 on its end). Integer coordinates use a delta in
space (the triangular kernel at integer offsets); rectified float `xy` use the bilinear kernel.
Two paths, equal up to rounding: a numba single pass (`jit.py`, float32 grid, the default) and
`np.bincount` over flat indices (float64, the fallback: `EMOTIVE_NO_NUMBA=1`, or no numba).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from emotive_core.events import InvalidEventsError, WindowColumns, prepare_window
from emotive_core.representations.grid_map import GridMap, on_grid
from emotive_core.representations.jit import accumulate, normalize_inplace

DEFAULT_NUM_BINS = 7  # supplementary: B = 7 bins per window


def _check_num_bins(num_bins: int) -> int:
    if int(num_bins) != num_bins or num_bins < 1:
        raise InvalidEventsError(f"num_bins: expected an integer >= 1, got {num_bins!r}")
    return int(num_bins)


def _time_split(dt: np.ndarray, t_start: int, t_end: int, num_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower bin `b0` (intp, in [0, B - 2]) and weight `frac` of bin `b0 + 1`, for B >= 2.

    dt: float64 [N], `t - t_start` in microseconds.
    """
    ts = dt * ((num_bins - 1) / float(t_end - t_start))  # t* in [0, B - 1]
    b0 = ts.astype(np.intp)  # floor, t* >= 0
    np.minimum(b0, num_bins - 2, out=b0)  # t* = B - 1 goes to bin B - 2 with frac 1
    ts -= b0
    return b0, ts


def splat_linear(
    idx: np.ndarray,
    weight: np.ndarray | None,
    fracs: Sequence[np.ndarray],
    strides: Sequence[int],
    size: int,
) -> np.ndarray:
    """float64 [size]: multilinear splatting by `np.bincount`, no per-event loop.

    Event i puts `weight[i] * prod_j (frac_j[i] if o_j else 1 - frac_j[i])` at flat index
    `idx[i] + sum_j o_j strides[j]` for every corner `o` in {0, 1}^D (`weight=None`: 1).
    Computed from the 2^D moments `bincount(idx, weight * prod_{j in S} frac_j)`, merged one
    dimension at a time: `(A - F)` stays, `F` shifts by the stride. Every corner index must
    be < size (pad the grid).
    """
    if not fracs:
        return np.bincount(idx, weights=weight, minlength=size).astype(np.float64, copy=False)
    frac, stride = fracs[-1], int(strides[-1])
    whole = splat_linear(idx, weight, fracs[:-1], strides[:-1], size)
    upper = splat_linear(idx, frac if weight is None else weight * frac, fracs[:-1], strides[:-1], size)
    whole -= upper  # the (1 - frac) share stays
    whole[stride:] += upper[: size - stride]  # the frac share moves one step along this axis
    return whole


def normalize_voxel(grid: np.ndarray) -> np.ndarray:
    """E-RAFT normalisation, in place: non-zero cells to zero mean and unit std (ddof=1, as torch).

    With one non-zero cell (std undefined) or std 0, only the mean is subtracted (as E-RAFT).
    """
    nz = grid != 0
    n = int(np.count_nonzero(nz))
    if n == 0:
        return grid
    vals = grid[nz].astype(np.float64)
    mean = vals.mean()
    vals -= mean
    std = float(np.sqrt(np.dot(vals, vals) / (n - 1))) if n > 1 else 0.0
    if std > 0:
        vals /= std
    grid[nz] = vals
    return grid


def voxel_from_columns(
    cols: WindowColumns, num_bins: int = DEFAULT_NUM_BINS, normalize: bool = True
) -> np.ndarray:
    """Event Voxel float32 [B, H, W] of an already checked window (see `event_voxel`)."""
    num_bins = _check_num_bins(num_bins)
    height, width = cols.height, cols.width
    hw = height * width
    if cols.size == 0:
        return np.zeros((num_bins, height, width), dtype=np.float32)
    size = num_bins * hw
    if num_bins == 1:
        b0 = np.zeros(cols.size, dtype=np.intp)
        fracs: list[np.ndarray] = []
    else:
        b0, frac = _time_split(cols.dt, cols.t_start, cols.t_end, num_bins)
        fracs = [frac]
    if cols.xy is None:
        # splat_linear's one-axis case, written out to reuse the temporaries (memory traffic).
        idx = np.multiply(cols.events["y"], width, dtype=np.intp)
        idx += cols.events["x"]
        b0 *= hw
        idx += b0
        flat = np.bincount(idx, weights=cols.pol, minlength=size)
        if fracs:
            upper = np.multiply(frac, cols.pol, out=frac)  # frac is ours: becomes the upper share
            up = np.bincount(idx, weights=upper, minlength=size)
            flat -= up  # the (1 - frac) share stays in b0
            flat[hw:] += up[: size - hw]  # the frac share moves to b0 + 1
        grid = flat.reshape(num_bins, height, width)
    else:
        # Bilinear kernel on a grid padded by one pixel each side; corners in the pad are
        # off the sensor and are cropped away (E-RAFT's mask).
        hp, wp = height + 2, width + 2
        fl = np.floor(cols.xy)
        ints = fl.astype(np.intp)  # x0 in [-1, W - 1], y0 in [-1, H - 1]
        idx = b0 * (hp * wp)
        idx += (ints[:, 1] + 1) * wp
        idx += ints[:, 0] + 1
        fracs += [cols.xy[:, 1] - fl[:, 1], cols.xy[:, 0] - fl[:, 0]]
        padded = splat_linear(idx, cols.pol, fracs, [hp * wp, wp, 1][-len(fracs) :], num_bins * hp * wp)
        grid = padded.reshape(num_bins, hp, wp)[:, 1:-1, 1:-1]
    if normalize:
        normalize_voxel(grid)
    return grid.astype(np.float32)


def event_voxel_and_dropped(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    num_bins: int = DEFAULT_NUM_BINS,
    normalize: bool = True,
    xy: np.ndarray | None = None,
    grid: GridMap | None = None,
) -> tuple[np.ndarray, int]:
    """`event_voxel` plus the number of rectified events dropped for missing the sensor."""
    num_bins = _check_num_bins(num_bins)
    fast = accumulate(events, sensor_size, t_start, t_end, xy, grid=grid, voxel_bins=num_bins)
    if fast is not None and fast.voxel is not None:
        return (normalize_inplace(fast.voxel) if normalize else fast.voxel), fast.dropped
    cols = prepare_window(on_grid(events, sensor_size, grid), sensor_size, t_start, t_end, xy)
    return voxel_from_columns(cols, num_bins, normalize), cols.dropped


def event_voxel(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    num_bins: int = DEFAULT_NUM_BINS,
    normalize: bool = True,
    xy: np.ndarray | None = None,
    grid: GridMap | None = None,
) -> np.ndarray:
    """Event Voxel, float32 [B, H, W] (paper eq. 1, E-RAFT time scaling and normalisation).

    events: `EVENT_DTYPE` [N], every `t` in [t_start, t_end] us (order does not matter).
    sensor_size: (height, width) pixels. xy: optional rectified float [N, 2] (x, y) pixels;
    events with no bilinear weight on the grid are dropped (count: `event_voxel_and_dropped`).
    normalize: E-RAFT's zero mean / unit std over non-zero cells. grid: the events are on
    `grid.sensor_size` and the voxel is built on `sensor_size` = `grid.size` (an input scale).
    """
    return event_voxel_and_dropped(events, sensor_size, t_start, t_end, num_bins, normalize, xy, grid)[0]
