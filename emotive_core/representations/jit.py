"""numba single-pass accumulation of the Event Voxel, Event Kymograph and sub-block counts.

One pass over the structured events checks each event (the checks of `prepare_window`) and
scatters it into whichever of the three outputs are asked for: the voxel (2 temporal taps x
a spatial delta, or x 4 bilinear taps for rectified `xy`) into a float32 grid, the padded
kymograph histograms (2 temporal taps x 1 or 2 spatial taps per axis) and the sub-block
counts into float64 arrays. The discretisations are exactly those of the numpy path in
`voxel.py` / `kymograph.py` (which stays as the fallback and reference); sums differ only
by rounding (the voxel is summed in float32, the dtype the model consumes).

Backend: numba when it imports and `EMOTIVE_NO_NUMBA` is unset (or "0"); compiled on first
use and cached on disk (`emotive_core.numba_kernels`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from emotive_core.events import EVENT_DTYPE, InvalidEventsError, prepare_window
from emotive_core.numba_kernels import KernelInt, LazyKernels, jit, readonly
from emotive_core.representations.grid_map import GridMap, GridMapError

_SPAN_MAX = 2**62  # windows longer than this (us) go the numpy way: no int64 overflow in t - t_start


# ------------------------------------------------------------------ kernels (plain Python, jitted)
# Events are read from the raw bytes of the structured array (x: u2 @ 0, y: u2 @ 2, t: i8 @ 4,
# p: i1 @ 12, 13 bytes a record): about twice as fast in numba as its record or field access.
_RECORD = 13
_LAYOUT_OK = (
    EVENT_DTYPE.itemsize == _RECORD
    and EVENT_DTYPE.fields is not None
    and [EVENT_DTYPE.fields[f][1] for f in "xytp"] == [0, 2, 4, 12]
)
# Events per chunk. A chunk is decoded and checked once into small columns that stay in L1,
# then each output takes its own tight loop over them: a loop mixing the voxel's cache-missing
# scatter with the others runs slower than the loops one after the other.
_CHUNK = 1024
_NO_MAP = readonly(np.zeros(0, np.int64))  # scatter_int's xmap / ymap: the events are on the grid


def _scatter_int_py(
    raw: np.ndarray,
    xmap: np.ndarray,
    ymap: np.ndarray,
    t_start: int,
    t_end: int,
    height: int,
    width: int,
    vox: np.ndarray,
    num_bins: int,
    vscale: float,
    kx: np.ndarray,
    ky: np.ndarray,
    kscale: float,
    cx: np.ndarray,
    cy: np.ndarray,
    num_subblocks: int,
) -> int:
    """Integer coordinates. Returns -1, or the index of the first event failing the checks.

    raw: uint8 [13 N], the bytes of an EVENT_DTYPE array. xmap / ymap: int64 [2^16], each sensor
    coordinate's column / row on the grid `height x width` (`grid_map.GridMap`; size 0: the events are
    on that grid already). vox: float32 [B H W] flat (size 0:
    not built); kx / ky: float64 flat [(T_k + 2) W] / [(T_k + 2) H] (size 0: not built); cx /
    cy: float64 flat [N_a W] / [N_a H] (size 0: not built). vscale = (B - 1) / span,
    kscale = T_k / span (per us).
    """
    n = raw.size // _RECORD
    hw = height * width
    span = t_end - t_start
    bscale = num_subblocks / span
    last_block = num_subblocks - 1
    do_vox, do_kym, do_cnt = vox.size > 0, kx.size > 0, cx.size > 0
    mapped = xmap.size > 0
    xs = np.empty(_CHUNK, np.int64)
    ys = np.empty(_CHUNK, np.int64)
    rel = np.empty(_CHUNK, np.int64)  # t - t_start, us, in [0, span]
    pol = np.empty(_CHUNK, np.float64)  # -1 / +1
    for start in range(0, n, _CHUNK):
        m = min(n - start, _CHUNK)
        for j in range(m):
            o = (start + j) * _RECORD
            x = np.int64(raw[o]) | (np.int64(raw[o + 1]) << 8)
            y = np.int64(raw[o + 2]) | (np.int64(raw[o + 3]) << 8)
            t = np.int64(0)
            for k in range(8):
                t |= np.int64(raw[o + 4 + k]) << (8 * k)
            p = np.int64(raw[o + 12])  # as uint8: a negative int8 reads > 1
            if mapped:
                x = xmap[x]
                y = ymap[y]
            if x >= width or y >= height or p > 1 or t < t_start or t > t_end:
                return start + j
            xs[j] = x
            ys[j] = y
            rel[j] = t - t_start
            pol[j] = np.float64(2 * p - 1)
        if do_vox:
            for j in range(m):
                pix = ys[j] * width + xs[j]
                if num_bins == 1:
                    vox[pix] += pol[j]
                    continue
                ts = np.float64(rel[j]) * vscale  # t* in [0, B - 1]
                b0: KernelInt = np.int64(ts)
                if b0 > num_bins - 2:
                    b0 = num_bins - 2  # t* = B - 1: bin B - 2 with weight 0, bin B - 1 with 1
                up = pol[j] * (ts - b0)
                idx = b0 * hw + pix
                vox[idx] += pol[j] - up
                vox[idx + hw] += up
        if do_kym:
            for j in range(m):
                u = np.float64(rel[j]) * kscale + 0.5  # padded row position, in [0.5, T_k + 0.5]
                c0 = np.int64(u)
                up = pol[j] * (u - c0)
                lo = pol[j] - up
                kx[c0 * width + xs[j]] += lo
                kx[(c0 + 1) * width + xs[j]] += up
                ky[c0 * height + ys[j]] += lo
                ky[(c0 + 1) * height + ys[j]] += up
        if do_cnt:
            for j in range(m):
                r = rel[j] * num_subblocks
                q: KernelInt = np.int64(np.float64(rel[j]) * bscale)  # floor(r / span), up to one off ...
                if q * span > r:
                    q -= 1
                elif (q + 1) * span <= r:
                    q += 1  # ... fixed exactly, without an integer division
                if q > last_block:
                    q = last_block  # t = t_end joins the last sub-block
                cx[q * width + xs[j]] += 1.0
                cy[q * height + ys[j]] += 1.0
    return -1


def _scatter_xy_py(
    raw: np.ndarray,
    xy: np.ndarray,
    t_start: int,
    t_end: int,
    height: int,
    width: int,
    vox: np.ndarray,
    num_bins: int,
    vscale: float,
    kx: np.ndarray,
    ky: np.ndarray,
    kscale: float,
    cx: np.ndarray,
    cy: np.ndarray,
    num_subblocks: int,
    out: np.ndarray,
) -> None:
    """Rectified float `xy [N, 2]` (x, y pixels): bilinear voxel, linear kymograph / counts.

    Events with `not (-1 < x < W and -1 < y < H)` touch no pixel and are dropped (the event
    fields x, y are not read). Writes out[0] = index of the first event failing the checks
    (-1: none), out[1] = dropped. Other arrays as `_scatter_int_py`.
    """
    n = raw.size // _RECORD
    hw = height * width
    span = t_end - t_start
    bscale = num_subblocks / span
    last_block = num_subblocks - 1
    do_vox, do_kym, do_cnt = vox.size > 0, kx.size > 0, cx.size > 0
    two = num_bins > 1
    x0s = np.empty(_CHUNK, np.int64)  # floor(x) in [-1, W - 1]
    y0s = np.empty(_CHUNK, np.int64)
    fxs = np.empty(_CHUNK, np.float64)  # x - floor(x), weight of column x0 + 1
    fys = np.empty(_CHUNK, np.float64)
    rel = np.empty(_CHUNK, np.int64)
    pol = np.empty(_CHUNK, np.float64)
    dropped = 0
    out[0] = -1
    for start in range(0, n, _CHUNK):
        stop = min(n, start + _CHUNK)
        m = 0  # kept events of this chunk
        for i in range(start, stop):
            o = i * _RECORD
            t = np.int64(0)
            for k in range(8):
                t |= np.int64(raw[o + 4 + k]) << (8 * k)
            p = np.int64(raw[o + 12])
            xf = xy[i, 0]
            yf = xy[i, 1]
            if p > 1 or t < t_start or t > t_end or not (np.isfinite(xf) and np.isfinite(yf)):
                out[0] = i
                out[1] = dropped
                return
            if not (xf > -1.0 and xf < width and yf > -1.0 and yf < height):
                dropped += 1
                continue
            x0f = math.floor(xf)
            y0f = math.floor(yf)
            x0s[m] = np.int64(x0f)
            y0s[m] = np.int64(y0f)
            fxs[m] = xf - x0f
            fys[m] = yf - y0f
            rel[m] = t - t_start
            pol[m] = np.float64(2 * p - 1)
            m += 1
        if do_vox:
            for j in range(m):
                x0, y0, fx, fy = x0s[j], y0s[j], fxs[j], fys[j]
                if two:
                    ts = np.float64(rel[j]) * vscale
                    b0: KernelInt = np.int64(ts)
                    if b0 > num_bins - 2:
                        b0 = num_bins - 2
                    w_up = pol[j] * (ts - b0)
                    w_lo = pol[j] - w_up
                else:
                    b0 = np.int64(0)
                    w_up = 0.0
                    w_lo = pol[j]
                for oy in range(2):
                    yy = y0 + oy
                    if yy < 0 or yy >= height:
                        continue
                    wy = fy if oy == 1 else 1.0 - fy
                    for ox in range(2):
                        xx = x0 + ox
                        if xx < 0 or xx >= width:
                            continue
                        w = wy * (fx if ox == 1 else 1.0 - fx)
                        idx = b0 * hw + yy * width + xx
                        vox[idx] += w_lo * w
                        if two:
                            vox[idx + hw] += w_up * w
        if do_kym:
            for j in range(m):
                x0, y0, fx, fy = x0s[j], y0s[j], fxs[j], fys[j]
                u = np.float64(rel[j]) * kscale + 0.5
                c0 = np.int64(u)
                up = pol[j] * (u - c0)
                lo = pol[j] - up
                r0x, r0y = c0 * width, c0 * height
                if x0 >= 0:
                    kx[r0x + x0] += lo * (1.0 - fx)
                    kx[r0x + width + x0] += up * (1.0 - fx)
                if x0 + 1 < width:
                    kx[r0x + x0 + 1] += lo * fx
                    kx[r0x + width + x0 + 1] += up * fx
                if y0 >= 0:
                    ky[r0y + y0] += lo * (1.0 - fy)
                    ky[r0y + height + y0] += up * (1.0 - fy)
                if y0 + 1 < height:
                    ky[r0y + y0 + 1] += lo * fy
                    ky[r0y + height + y0 + 1] += up * fy
        if do_cnt:
            for j in range(m):
                x0, y0, fx, fy = x0s[j], y0s[j], fxs[j], fys[j]
                r = rel[j] * num_subblocks
                q: KernelInt = np.int64(np.float64(rel[j]) * bscale)
                if q * span > r:
                    q -= 1
                elif (q + 1) * span <= r:
                    q += 1
                if q > last_block:
                    q = last_block
                if x0 >= 0:
                    cx[q * width + x0] += 1.0 - fx
                if x0 + 1 < width:
                    cx[q * width + x0 + 1] += fx
                if y0 >= 0:
                    cy[q * height + y0] += 1.0 - fy
                if y0 + 1 < height:
                    cy[q * height + y0 + 1] += fy
    out[1] = dropped


def _normalize_py(grid: np.ndarray) -> None:
    """E-RAFT normalisation of a flat float32 grid in place (as `voxel.normalize_voxel`).

    Non-zero cells to zero mean and unit std (ddof=1), float64 statistics; with one non-zero
    cell or std 0 only the mean is subtracted. Branch-free loops (zero cells add 0 to the
    sum and are selected away), compiled with re-association so that they vectorise.
    """
    n = 0
    total = 0.0
    for i in range(grid.size):
        v = np.float64(grid[i])
        n += v != 0
        total += v
    if n == 0:
        return
    mean = total / n
    ss = 0.0
    for i in range(grid.size):
        v = np.float64(grid[i])
        d = v - mean
        ss += d * d if v != 0 else 0.0
    std = math.sqrt(ss / (n - 1)) if n > 1 else 0.0
    inv = 1.0 / std if std > 0 else 1.0
    for i in range(grid.size):
        v = np.float64(grid[i])
        grid[i] = (v - mean) * inv if v != 0 else 0.0


# ------------------------------------------------------------------ backend
@dataclass(frozen=True)
class _Kernels:
    scatter_int: Callable[..., Any]
    scatter_xy: Callable[..., Any]
    normalize: Callable[..., Any]


def _build() -> _Kernels:
    """Compile (or load) the one signature of each kernel the driver uses."""
    k = _Kernels(jit(_scatter_int_py), jit(_scatter_xy_py), jit(_normalize_py, fastmath={"reassoc"}))
    ev = np.zeros(2, dtype=EVENT_DTYPE)
    ev["t"] = [0, 1]
    raw = readonly(ev.view(np.uint8))
    f32, f64 = np.zeros(2, np.float32), np.zeros(6, np.float64)
    k.scatter_int(raw, _NO_MAP, _NO_MAP, 0, 1, 1, 1, f32, 2, 1.0, f64, f64, 2.0, f64[:2], f64[:2], 2)
    xy = readonly(np.zeros((2, 2), np.float64))
    k.scatter_xy(raw, xy, 0, 1, 1, 1, f32, 2, 1.0, f64, f64, 2.0, f64[:2], f64[:2], 2, np.zeros(2, np.int64))
    k.normalize(f32)
    return k


#: The representation kernels (`KERNELS.compile_s`: seconds the first use took).
KERNELS: LazyKernels[_Kernels] = LazyKernels("the representation kernels", _build)


def backend() -> Literal["numba", "numpy"]:
    """The path the representations take now (compiles the numba kernels if needed)."""
    return KERNELS.backend()


# ------------------------------------------------------------------ driver
@dataclass
class Accumulated:
    """Raw one-pass sums of one window.

    voxel: float32 [B, H, W], not normalised (None: not asked). hx / hy: float64 padded
    kymograph histograms [T_k + 2, W] / [T_k + 2, H], rows 0 and T_k + 1 hold bins -1 and T_k,
    not blurred (None: not asked). cx / cy: float64 sub-block counts [N_a, W] / [N_a, H]
    (None: not asked). dropped: rectified events that missed the sensor.
    """

    voxel: np.ndarray | None
    hx: np.ndarray | None
    hy: np.ndarray | None
    cx: np.ndarray | None
    cy: np.ndarray | None
    dropped: int


def accumulate(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    xy: np.ndarray | None,
    *,
    grid: GridMap | None = None,
    voxel_bins: int = 0,
    kymograph_bins: int = 0,
    num_subblocks: int = 0,
) -> Accumulated | None:
    """One checked pass over the window's events building the outputs asked for (count > 0).

    Returns None where the fast path does not apply (numba off or unusable, events not of
    exactly `EVENT_DTYPE`, odd `xy`, an empty window, a span >= 2^62 us): the caller takes
    the numpy path, whose `prepare_window` raises for bad input. Bad events found in the
    pass raise the same InvalidEventsError as `prepare_window` (it is called to word it).
    Counts must already be checked (integers >= 1, or 0 for "not asked"). grid: the events are on
    `grid.sensor_size` and are scattered onto `sensor_size` = `grid.size` through its tables
    (GridMapError with `xy`: rectified coordinates are not scaled here).
    """
    if not _LAYOUT_OK or not isinstance(events, np.ndarray):
        return None
    if events.dtype != EVENT_DTYPE or events.ndim != 1 or events.size == 0:
        return None
    try:
        height, width = (int(v) for v in sensor_size)
        t_start, t_end = int(t_start), int(t_end)
    except (TypeError, ValueError):
        return None
    if height <= 0 or width <= 0 or not 0 < t_end - t_start < _SPAN_MAX:
        return None
    if grid is not None and xy is not None:
        raise GridMapError("grid and xy are exclusive: rectified coordinates are not scaled by a grid map")
    if grid is not None and grid.size != (height, width):
        return None  # the numpy path's on_grid names the mismatch
    if xy is not None:
        xy = np.asarray(xy)
        if xy.ndim != 2 or xy.shape != (events.size, 2) or xy.dtype.kind != "f":
            return None
        xy = readonly(np.ascontiguousarray(xy, dtype=np.float64))
    k = KERNELS.select("auto")
    if k is None:
        return None
    span = float(t_end - t_start)
    f32_empty, f64_empty = np.zeros(0, np.float32), np.zeros(0, np.float64)
    vox = np.zeros(voxel_bins * height * width, np.float32) if voxel_bins else f32_empty
    rows = kymograph_bins + 2
    kx = np.zeros(rows * width) if kymograph_bins else f64_empty
    ky = np.zeros(rows * height) if kymograph_bins else f64_empty
    cx = np.zeros(num_subblocks * width) if num_subblocks else f64_empty
    cy = np.zeros(num_subblocks * height) if num_subblocks else f64_empty
    args = (
        vox,
        max(voxel_bins, 1),
        (voxel_bins - 1) / span,
        kx,
        ky,
        kymograph_bins / span,
        cx,
        cy,
        max(num_subblocks, 1),
    )
    dropped = 0
    raw = readonly(np.ascontiguousarray(events).view(np.uint8))
    if xy is None:
        xmap, ymap = (grid.x, grid.y) if grid is not None else (_NO_MAP, _NO_MAP)
        bad = int(k.scatter_int(raw, xmap, ymap, t_start, t_end, height, width, *args))
    else:
        status = np.zeros(2, np.int64)
        k.scatter_xy(raw, xy, t_start, t_end, height, width, *args, status)
        bad, dropped = int(status[0]), int(status[1])
    if bad >= 0:
        on_grid = events if grid is None else grid.apply(events)
        prepare_window(on_grid, (height, width), t_start, t_end, xy)  # raises, worded as the numpy path
        raise InvalidEventsError(f"events[{bad}]: fails the window checks (prepare_window missed it)")
    return Accumulated(
        vox.reshape(voxel_bins, height, width) if voxel_bins else None,
        kx.reshape(rows, width) if kymograph_bins else None,
        ky.reshape(rows, height) if kymograph_bins else None,
        cx.reshape(num_subblocks, width) if num_subblocks else None,
        cy.reshape(num_subblocks, height) if num_subblocks else None,
        dropped,
    )


def normalize_inplace(grid: np.ndarray) -> np.ndarray:
    """E-RAFT normalisation of a C-contiguous float32 voxel in place (numba); returns it."""
    k = KERNELS.get()
    if k is None:  # only reached after accumulate() succeeded, so numba works
        raise RuntimeError(f"numba kernels unavailable: {KERNELS.error}")
    k.normalize(grid.reshape(-1))
    return grid


__all__ = ["KERNELS", "Accumulated", "accumulate", "backend", "normalize_inplace"]
