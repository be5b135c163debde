"""Dense event representations: Event Voxel (paper eq. 1) and Event Kymograph (paper eq. 2)."""

from __future__ import annotations

import numpy as np

from emotive_core.events import prepare_window
from emotive_core.representations.grid_map import GridMap, grid_map, on_grid
from emotive_core.representations.jit import accumulate, backend, normalize_inplace
from emotive_core.representations.kymograph import DEFAULT_NUM_BINS as DEFAULT_KYMOGRAPH_BINS
from emotive_core.representations.kymograph import (
    DEFAULT_SIGMA_BINS,
    DEFAULT_TRUNCATE,
    Kymograph,
    _check_count,
    density_map,
    event_kymograph,
    finish_kymograph,
    gaussian_kernel,
    kymograph_from_columns,
    split_subblocks,
    subblock_counts,
    subblock_counts_from_columns,
)
from emotive_core.representations.voxel import DEFAULT_NUM_BINS as DEFAULT_VOXEL_BINS
from emotive_core.representations.voxel import (
    _check_num_bins,
    event_voxel,
    event_voxel_and_dropped,
    voxel_from_columns,
)


def event_voxel_and_kymograph(
    events: np.ndarray,
    sensor_size: tuple[int, int],
    t_start: int,
    t_end: int,
    *,
    voxel_bins: int = DEFAULT_VOXEL_BINS,
    normalize: bool = True,
    kymograph_bins: int = DEFAULT_KYMOGRAPH_BINS,
    sigma_bins: float = DEFAULT_SIGMA_BINS,
    xy: np.ndarray | None = None,
    num_subblocks: int | None = None,
    grid: GridMap | None = None,
) -> tuple[np.ndarray, Kymograph]:
    """`event_voxel` and `event_kymograph` of one window, checking and reading the events once.

    Returns (voxel float32 [B, H, W], Kymograph(kx [T_k, W], ky [T_k, H], dropped)); with
    `num_subblocks = N_a` the Kymograph also carries `subblock_counts` (counts_x [N_a, W],
    counts_y [N_a, H]), from the same pass (numba: one pass over the events for all three).
    grid: the events are on `grid.sensor_size`, the outputs on `sensor_size` = `grid.size` (an input
    scale; the numba pass reads the grid's tables, no scaled copy of the events is made).
    """
    voxel_bins = _check_num_bins(voxel_bins)
    kymograph_bins = _check_count("kymograph_bins", kymograph_bins)
    n_sub = 0 if num_subblocks is None else _check_count("num_subblocks", num_subblocks)
    kernel = gaussian_kernel(float(sigma_bins), DEFAULT_TRUNCATE)
    counts = {"voxel_bins": voxel_bins, "kymograph_bins": kymograph_bins, "num_subblocks": n_sub}
    fast = accumulate(events, sensor_size, t_start, t_end, xy, grid=grid, **counts)
    if fast is not None and fast.voxel is not None and fast.hx is not None and fast.hy is not None:
        voxel = normalize_inplace(fast.voxel) if normalize else fast.voxel
        kymo = finish_kymograph(fast.hx, fast.hy, kernel, fast.dropped)
        if n_sub and fast.cx is not None and fast.cy is not None:
            kymo.counts_x, kymo.counts_y = fast.cx.astype(np.float32), fast.cy.astype(np.float32)
        return voxel, kymo
    cols = prepare_window(on_grid(events, sensor_size, grid), sensor_size, t_start, t_end, xy)
    voxel = voxel_from_columns(cols, voxel_bins, normalize)
    kymo = kymograph_from_columns(cols, kymograph_bins, sigma_bins)
    if n_sub:
        kymo.counts_x, kymo.counts_y = subblock_counts_from_columns(cols, n_sub)
    return voxel, kymo


__all__ = [
    "GridMap",
    "Kymograph",
    "backend",
    "density_map",
    "event_kymograph",
    "event_voxel",
    "event_voxel_and_dropped",
    "event_voxel_and_kymograph",
    "grid_map",
    "split_subblocks",
    "subblock_counts",
]
