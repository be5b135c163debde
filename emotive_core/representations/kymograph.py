"""Event Kymograph (paper eq. 2), its temporal sub-blocks and the density map (section 3.3.1).

`K_x(tau, x) = sum_i p_i k(x - x_i) g(tau - t_i | sigma)`, `g(a | sigma) = exp(-(a / sigma)^2)`
(the paper's form, no 1/2), `K_y` the same over rows. Discretisation (docs/design-choices.md): the
window [t_start, t_end] is cut into `T_k` bins, sampled at the bin centres
`c + 1/2` (in bins); each event is split linearly between the two nearest centres (bins -1
and T_k included, so no mass is lost at the window ends) and the histogram is convolved along
time with `g` sampled at integer bin offsets, truncated at `ceil(truncate * sigma)` bins.
The exact discrete model is therefore, per event at bin position `u_i`:
`K(c) = sum_i p_i k(x - x_i) sum_m g(c - m) max(0, 1 - |m - u_i|)` over integers `m`,
which tends to the continuous `g(c - u_i)` for `sigma >= 1` bin.

The histograms and sub-block counts are summed by a numba single pass (`jit.py`) where it is
available, else by `np.bincount` (the fallback, `EMOTIVE_NO_NUMBA=1`); both in float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import correlate1d

from emotive_core.events import InvalidEventsError, WindowColumns, prepare_window
from emotive_core.representations.jit import accumulate
from emotive_core.representations.voxel import splat_linear

DEFAULT_NUM_BINS = 120  # T_k per 100 ms window (paper's ablation optimum)
# Paper section 4 gives sigma = 10 without a unit (sec. 3.1 speaks of "10 us" precision: 0.012 bins, no
# blur). Read in the kymograph's bins (833 us each at T_k = 120 per 100 ms: 8.3 ms of blur); the
# ablation over 10 us and 0.5, 1, 2, 10 bins at the CPU config's 2,000 steps chose it (docs/fidelity.md).
DEFAULT_SIGMA_BINS = 10.0
DEFAULT_TRUNCATE = 3.0  # Gaussian cut at ~3 sigma (exp(-9) ~ 1.2e-4 of the peak)
DEFAULT_NUM_SUBBLOCKS = 6  # N_a
DEFAULT_DOWNSAMPLE = 8  # D_s at 1/8 resolution


@dataclass
class Kymograph:
    """kx: float32 [T_k, W] (x-t projection); ky: float32 [T_k, H] (y-t projection).

    dropped: rectified events that missed the sensor (0 for integer coordinates).
    counts_x / counts_y: sub-block counts `kbar_x [N_a, W]` / `kbar_y [N_a, H]` float32 (as
    `subblock_counts`), filled only by `event_voxel_and_kymograph(..., num_subblocks=N_a)`.
    """

    kx: np.ndarray
    ky: np.ndarray
    dropped: int = 0
    counts_x: np.ndarray | None = None
    counts_y: np.ndarray | None = None

    @property
    def num_bins(self) -> int:
        """T_k."""
        return int(self.kx.shape[0])


def gaussian_kernel(sigma_bins: float, truncate: float = DEFAULT_TRUNCATE) -> np.ndarray:
    """float64 [2R + 1]: `exp(-(a / sigma)^2)` at integer offsets `a`, `R = ceil(truncate * sigma)`."""
    if not math.isfinite(sigma_bins) or sigma_bins < 0:
        raise InvalidEventsError(f"sigma_bins: expected a finite value >= 0 (bins), got {sigma_bins!r}")
    if not math.isfinite(truncate) or truncate <= 0:
        raise InvalidEventsError(f"truncate: expected a finite value > 0 (sigmas), got {truncate!r}")
    if sigma_bins == 0:
        return np.ones(1)
    radius = math.ceil(truncate * sigma_bins)
    a = np.arange(-radius, radius + 1, dtype=np.float64)
    return np.exp(-((a / sigma_bins) ** 2))


def _check_count(name: str, value: int, minimum: int = 1) -> int:
    if int(value) != value or value < minimum:
        raise InvalidEventsError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _integer_axis_histogram(
    col: np.ndarray,
    length: int,
    weight: np.ndarray,
    upper: np.ndarray,
    row0: np.ndarray,
    rows: int,
    idx: np.ndarray,
) -> np.ndarray:
    """float64 [rows, length]: `weight - upper` at (row0, col) and `upper` at (row0 + 1, col).

    The linear time split of `splat_linear` with the upper share `upper = weight * frac` given;
    `idx` is a scratch intp buffer of the events' length.
    """
    size = rows * length
    np.multiply(row0, length, out=idx)
    idx += col  # integer columns (uint16)
    whole = np.bincount(idx, weights=weight, minlength=size)
    up = np.bincount(idx, weights=upper, minlength=size)
    whole -= up
    whole[length:] += up[: size - length]
    return whole.reshape(rows, length)


def _axis_histogram(
    col0: np.ndarray,
    col_frac: np.ndarray,
    length: int,
    weight: np.ndarray,
    row0: np.ndarray,
    row_frac: np.ndarray,
    rows: int,
) -> np.ndarray:
    """float64 [rows, length]: `weight` split linearly over rows (row0, row0 + 1) and columns
    (col0, col0 + 1) for float coordinates (`col0` in [-1, length - 1])."""
    lp = length + 2  # one pad column each side, cropped: off-sensor corners
    idx = row0 * lp
    idx += col0 + 1
    out = splat_linear(idx, weight, [row_frac, col_frac], [lp, 1], rows * lp)
    return out.reshape(rows, lp)[:, 1:-1]


def finish_kymograph(hx: np.ndarray, hy: np.ndarray, kernel: np.ndarray, dropped: int) -> Kymograph:
    """Blur padded float64 histograms `[T_k + 2, L]` along time with `kernel`, crop, cast to float32."""
    if kernel.size > 1:
        hx = correlate1d(hx, kernel, axis=0, mode="constant", cval=0.0)
        hy = correlate1d(hy, kernel, axis=0, mode="constant", cval=0.0)
    return Kymograph(hx[1:-1].astype(np.float32), hy[1:-1].astype(np.float32), dropped)


def kymograph_from_columns(
    cols: WindowColumns,
    num_bins: int = DEFAULT_NUM_BINS,
    sigma_bins: float = DEFAULT_SIGMA_BINS,
    *,
    truncate: float = DEFAULT_TRUNCATE,
) -> Kymograph:
    """Event Kymograph of an already checked window (see `event_kymograph`)."""
    num_bins = _check_count("num_bins", num_bins)
    kernel = gaussian_kernel(float(sigma_bins), float(truncate))
    height, width = cols.height, cols.width
    rows = num_bins + 2  # padded: rows 0 and T_k + 1 hold bins -1 and T_k
    if cols.size == 0:
        return Kymograph(
            np.zeros((num_bins, width), np.float32), np.zeros((num_bins, height), np.float32), cols.dropped
        )
    pol = cols.pol
    u = cols.dt * (num_bins / float(cols.t_end - cols.t_start))
    u += 0.5  # bin position + 1 (padded row index): in [0.5, T_k + 0.5]
    c0 = u.astype(np.intp)  # floor: padded row of the lower centre, in [0, T_k]
    u -= c0  # weight of the upper centre
    if cols.xy is None:
        upper = np.multiply(u, pol, out=u)  # the upper share, shared by both axes (u is ours)
        idx = np.empty_like(c0)  # one index buffer for both axes
        hx = _integer_axis_histogram(cols.events["x"], width, pol, upper, c0, rows, idx)
        hy = _integer_axis_histogram(cols.events["y"], height, pol, upper, c0, rows, idx)
    else:
        fl = np.floor(cols.xy)
        ints = fl.astype(np.intp)
        hx = _axis_histogram(ints[:, 0], cols.xy[:, 0] - fl[:, 0], width, pol, c0, u, rows)
        hy = _axis_histogram(ints[:, 1], cols.xy[:, 1] - fl[:, 1], height, pol, c0, u, rows)
    return finish_kymograph(hx, hy, kernel, cols.dropped)


def event_kymograph(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    num_bins: int = DEFAULT_NUM_BINS,
    sigma_bins: float = DEFAULT_SIGMA_BINS,
    xy: np.ndarray | None = None,
    *,
    truncate: float = DEFAULT_TRUNCATE,
) -> Kymograph:
    """Event Kymograph of one window: `kx [T_k, W]`, `ky [T_k, H]` float32, signed polarity.

    events: `EVENT_DTYPE` [N], every `t` in [t_start, t_end] us (any order). sensor_size:
    (height, width). sigma_bins: Gaussian scale in bins (0: no blur). xy: optional rectified
    float [N, 2] (linear spatial kernel; events missing the sensor are dropped and counted).
    """
    num_bins = _check_count("num_bins", num_bins)
    kernel = gaussian_kernel(float(sigma_bins), float(truncate))
    fast = accumulate(events, sensor_size, t_start, t_end, xy, kymograph_bins=num_bins)
    if fast is not None and fast.hx is not None and fast.hy is not None:
        return finish_kymograph(fast.hx, fast.hy, kernel, fast.dropped)
    cols = prepare_window(events, sensor_size, t_start, t_end, xy)
    return kymograph_from_columns(cols, num_bins, sigma_bins, truncate=truncate)


def split_subblocks(k: np.ndarray, num_subblocks: int = DEFAULT_NUM_SUBBLOCKS) -> np.ndarray:
    """View [N_a, T_k / N_a, L] of a kymograph axis `k [T_k, L]` cut into equal time sub-blocks."""
    num_subblocks = _check_count("num_subblocks", num_subblocks)
    k = np.asarray(k)
    if k.ndim != 2:
        raise InvalidEventsError(f"split_subblocks: expected a [T_k, L] array, got shape {k.shape}")
    if k.shape[0] % num_subblocks:
        raise InvalidEventsError(
            f"split_subblocks: T_k = {k.shape[0]} bins is not divisible by num_subblocks = {num_subblocks}"
        )
    return k.reshape(num_subblocks, k.shape[0] // num_subblocks, k.shape[1])


def subblock_counts(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    num_subblocks: int = DEFAULT_NUM_SUBBLOCKS,
    xy: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Unsigned event counts per sub-block: `kbar_x [N_a, W]`, `kbar_y [N_a, H]`, float32.

    Sub-block n (0-based) holds `t_start + n dt / N_a <= t < t_start + (n + 1) dt / N_a`
    (integer arithmetic); `t = t_end` goes to the last one. With rectified `xy`, each event
    is split linearly between its two nearest columns (rows); off-sensor events are dropped.
    """
    num_subblocks = _check_count("num_subblocks", num_subblocks)
    fast = accumulate(events, sensor_size, t_start, t_end, xy, num_subblocks=num_subblocks)
    if fast is not None and fast.cx is not None and fast.cy is not None:
        return fast.cx.astype(np.float32), fast.cy.astype(np.float32)
    cols = prepare_window(events, sensor_size, t_start, t_end, xy)
    return subblock_counts_from_columns(cols, num_subblocks)


def subblock_counts_from_columns(
    cols: WindowColumns, num_subblocks: int = DEFAULT_NUM_SUBBLOCKS
) -> tuple[np.ndarray, np.ndarray]:
    """`subblock_counts` of an already checked window (numpy path)."""
    num_subblocks = _check_count("num_subblocks", num_subblocks)
    height, width, events, xy = cols.height, cols.width, cols.events, cols.xy
    t_start, t_end = cols.t_start, cols.t_end
    if events.size == 0:
        return np.zeros((num_subblocks, width), np.float32), np.zeros((num_subblocks, height), np.float32)
    block = (events["t"] - t_start) * num_subblocks // (t_end - t_start)
    np.minimum(block, num_subblocks - 1, out=block)  # t = t_end joins the last sub-block
    block = block.astype(np.intp)
    out = []
    for axis, length in ((0, width), (1, height)):
        if xy is None:
            idx = block * length
            idx += cols.x if axis == 0 else cols.y
            out.append(np.bincount(idx, minlength=num_subblocks * length).reshape(num_subblocks, length))
            continue
        fl = np.floor(xy[:, axis])
        lp = length + 2  # pad columns, cropped: off-sensor corners
        idx = block * lp
        idx += fl.astype(np.intp) + 1
        acc = splat_linear(idx, None, [xy[:, axis] - fl], [1], num_subblocks * lp)
        out.append(acc.reshape(num_subblocks, lp)[:, 1:-1])
    return out[0].astype(np.float32), out[1].astype(np.float32)


def _pool_1d(k: np.ndarray, factor: int) -> np.ndarray:
    """[N, L] -> [N, ceil(L / factor)]: zero-pad L to a multiple of `factor`, then mean."""
    n, length = k.shape
    padded = -(-length // factor) * factor
    if padded != length:
        k = np.concatenate([k, np.zeros((n, padded - length), dtype=k.dtype)], axis=1)
    return k.reshape(n, padded // factor, factor).mean(axis=2)


def density_map(kbar_x: np.ndarray, kbar_y: np.ndarray, downsample: int = DEFAULT_DOWNSAMPLE) -> np.ndarray:
    """Density `D_s` float32 [N_a, ceil(H / f), ceil(W / f)], `f = downsample`.

    `E_s(n, y, x) = kbar_x[n, x] kbar_y[n, y]`, average-pooled f x f (zero padding to a
    multiple of f). E_s is an outer product, so the pooling factorises: pool each axis,
    then take the outer product (the full [N_a, H, W] is never built).
    """
    downsample = _check_count("downsample", downsample)
    kbar_x, kbar_y = np.asarray(kbar_x, dtype=np.float64), np.asarray(kbar_y, dtype=np.float64)
    if kbar_x.ndim != 2 or kbar_y.ndim != 2:
        raise InvalidEventsError(
            f"density_map: expected kbar_x [N_a, W] and kbar_y [N_a, H], "
            f"got {kbar_x.shape} and {kbar_y.shape}"
        )
    if kbar_x.shape[0] != kbar_y.shape[0]:
        raise InvalidEventsError(
            f"density_map: sub-block counts differ: kbar_x has {kbar_x.shape[0]}, kbar_y {kbar_y.shape[0]}"
        )
    px = _pool_1d(kbar_x, downsample)
    py = _pool_1d(kbar_y, downsample)
    return (py[:, :, None] * px[:, None, :]).astype(np.float32)


__all__ = [
    "DEFAULT_NUM_BINS",
    "DEFAULT_SIGMA_BINS",
    "Kymograph",
    "density_map",
    "event_kymograph",
    "gaussian_kernel",
    "split_subblocks",
    "subblock_counts",
]
